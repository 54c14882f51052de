"""Ctrl-C during a set-params upload: held until the upload has finished (verified, or rolled
back), so the vehicle is never left half-written and rtlctl can say which it holds. A second
Ctrl-C stops at once and says the values may be mixed."""

from __future__ import annotations

import signal
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import asyncio

DEFAULT = "interrupted (Ctrl-C): rtlctl stopped; it sent nothing more."
BEFORE_WRITES = "interrupted (Ctrl-C) before any write: nothing was written."
TWICE = ("interrupted twice (Ctrl-C) while writing: the parameters may be partly written — "
         "check them with `rtlctl diff PROFILE` before flight")


class UploadLatch:
    """Armed from the moment the writes begin until the upload returns."""

    def __init__(self) -> None:
        self.pressed = 0
        self.single = False  # one vehicle's upload (the fleet path reports on its own)
        self._loop: asyncio.AbstractEventLoop | None = None

    def arm(self) -> None:
        import asyncio  # here: `set-params --help` needs no event loop

        self._loop = asyncio.get_running_loop()
        self._loop.add_signal_handler(signal.SIGINT, self._press)

    def disarm(self) -> None:
        if self._loop is not None:
            self._loop.remove_signal_handler(signal.SIGINT)
            self._loop = None

    def _press(self) -> None:
        self.pressed += 1
        if self.pressed > 1:
            self.disarm()
            raise KeyboardInterrupt

    def message(self) -> str:
        """What a KeyboardInterrupt that reached the runner means for the vehicle."""
        if self.pressed > 1:
            return TWICE
        return BEFORE_WRITES if self.single else DEFAULT

    @staticmethod
    def finished(report_message: str) -> str:
        return f"interrupted (Ctrl-C) while writing; rtlctl finished the upload first: " \
               f"{report_message}"
