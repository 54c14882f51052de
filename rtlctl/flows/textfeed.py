"""The autopilot's STATUSTEXT from the moment the feed is opened, for the watch that follows.

Opened before Return is sent: PX4 says "RTL: start return at ..." as the mode engages, before
the watch loop starts — the line the crew most wants to see, and lost otherwise. Light on
purpose: `return` opens it before the trigger, and the watch (rtlctl.flows.watch, rich and the
dashboard) loads after it.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rtlctl.core.monitor import Monitor
    from rtlctl.vehicle import Vehicle


class TextFeed:
    """PX4's STATUSTEXT from the moment the feed is opened, kept until a monitor takes them.

    Opened before Return is sent: PX4 says "RTL: start return at ..." as the mode engages, before
    the watch loop starts — the line the crew most wants to see, and lost otherwise.
    """

    def __init__(
        self, vehicle: Vehicle, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self._clock = clock
        self._kept: list[tuple[float, str]] = []
        self._monitor: Monitor | None = None
        self._task = asyncio.create_task(self._pump(vehicle))

    @classmethod
    async def open(cls, vehicle: Vehicle) -> TextFeed:
        feed = cls(vehicle)
        await asyncio.sleep(0)  # the subscription is in place before anything is sent
        return feed

    async def _pump(self, vehicle: Vehicle) -> None:
        async for text in vehicle.status_texts():
            now = self._clock()
            if self._monitor is not None:
                self._monitor.add_text(text, now)
            else:
                self._kept.append((now, text))

    def attach(self, monitor: Monitor) -> None:
        for time_s, text in self._kept:
            monitor.add_text(text, max(time_s, monitor.start_s))
        self._kept.clear()
        self._monitor = monitor

    async def aclose(self) -> None:
        if not self._task.done():
            self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self._task
