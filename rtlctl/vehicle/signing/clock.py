"""The signing timestamp and link id, persisted so that a restart never reuses a timestamp.

A vehicle drops a signed message whose timestamp is not newer than the last one of its stream
(system, component, link id). rtlctl's clock follows the wall clock (10 µs units since 2015) and
never goes back: the state file holds a reservation RESERVE_TICKS ahead of the last timestamp
used, written before that reservation is reached, so a restarted rtlctl — even after the wall
clock stepped back — starts past everything the last run sent. Each connection also takes the
next link id, so two rtlctl processes on one vehicle are two streams, not one going backwards.
The file is written with the one atomic writer (base/outpaths.py) and holds no key.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from rtlctl.base.errors import UsageError
from rtlctl.base.mavsign import TICKS_PER_S, now_ticks
from rtlctl.base.outpaths import write_atomically

RESERVE_TICKS = 60 * TICKS_PER_S  # one minute of clock per write of the state file
STATE_NAME = "signing.json"


def state_dir() -> Path:
    """$XDG_STATE_HOME/rtlctl, else ~/.local/state/rtlctl (created 0700 on first use)."""
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local",
                                                            "state")
    return Path(base) / "rtlctl"


def _read(path: Path) -> dict[str, int]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {k: v for k, v in data.items() if isinstance(v, int) and not isinstance(v, bool)}


class SigningClock:
    """One connection's link id and its ever-increasing timestamp."""

    def __init__(self, path: Path | None = None) -> None:
        self.path = path or state_dir() / STATE_NAME
        try:
            self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(
                f"cannot keep the MAVLink signing timestamp in {self.path.parent} "
                f"({exc.strerror}): set XDG_STATE_HOME to a folder you may write"
            ) from None
        stored = _read(self.path)
        self.link_id = stored.get("next_link_id", 0) % 256
        self._ticks = max(now_ticks(), stored.get("reserved_until", 0) + 1)
        self._reserved = 0
        self._reserve(next_link_id=(self.link_id + 1) % 256)

    def _reserve(self, next_link_id: int | None = None) -> None:
        reserved = self._ticks + RESERVE_TICKS
        stored = _read(self.path)  # another rtlctl may have moved it on meanwhile
        state = {
            "reserved_until": max(reserved, stored.get("reserved_until", 0)),
            "next_link_id": stored.get("next_link_id", 0) if next_link_id is None
            else next_link_id,
        }
        write_atomically(str(self.path), json.dumps(state) + "\n")
        self._reserved = reserved

    def next(self) -> int:
        """The timestamp for the next message sent: newer than every one before it."""
        self._ticks = max(self._ticks + 1, now_ticks())
        self.keep_reserved()
        return self._ticks

    def keep_reserved(self) -> None:
        """Move the reservation on once half of it is used (also while the native relay signs:
        vehicle/signing/native.py hands its timestamps back here every few seconds)."""
        self._ticks = max(self._ticks, now_ticks())
        if self._ticks >= self._reserved - RESERVE_TICKS // 2:
            # Mid-flight a full disk must not stop the link: signing goes on, and the
            # reservation is tried again with the next message.
            with contextlib.suppress(UsageError):
                self._reserve()

    def heard(self, ticks: int) -> None:
        """A verified message's timestamp: our clock never runs behind the vehicle's."""
        self._ticks = max(self._ticks, ticks)
