"""A module imported on a thread while the caller does something slow of its own.

`rtlctl return` is typed in an emergency: its flow's modules (the watch, the dashboard, the
fallback) take a good part of a second to load, and MAVSDK's discovery takes about as long, so
the command line starts both at once (issue 17). An import error surfaces where the module is
awaited, exactly as a plain import would raise it.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import threading
from types import ModuleType


class Preload:
    def __init__(self, name: str) -> None:
        self.name = name
        self._thread = threading.Thread(target=self._load, name=f"preload {name}", daemon=True)
        self._thread.start()

    def _load(self) -> None:
        # raised again, in the caller, by module()
        with contextlib.suppress(BaseException):
            importlib.import_module(self.name)

    async def module(self) -> ModuleType:
        """The module, once loaded (waits on a worker thread, never on the loop)."""
        if self._thread.is_alive():
            await asyncio.to_thread(self._thread.join)
        return importlib.import_module(self.name)
