"""A small real-MAVSDK client for the sim's tests (not the adapter: these pin the sim itself).

    async with mavsdk_client(sim.connect_url) as c:
        await c.action.arm()

The loop gets a daemon-thread default executor (mavsdk4-notes.md pitfall 1) and MAVSDK's own log
is swallowed. Plugins are released before `Mavsdk.destroy()`.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from rtlctl.vehicle._threads import install_default_executor

T = TypeVar("T")


_silenced = False  # our own swallow-all callback is subscribed


def _silence() -> None:
    global _silenced
    try:
        from rtlctl.vehicle import logsink

        logsink.install()
    except Exception:  # adapter not importable: install our own swallow-all callback once
        import mavsdk

        if not _silenced:
            mavsdk.log_subscribe(lambda *_a: True)
            _silenced = True


@dataclass
class Client:
    mavsdk: Mavsdk
    system: System
    action: ActionAsync
    param: ParamAsync
    telemetry: TelemetryAsync
    offboard: OffboardAsync

    async def wait(
        self, get: Callable[[], Awaitable[T]], ok: Callable[[T], bool], timeout_s: float = 20.0
    ) -> T:
        """Poll a cached getter until `ok(value)`; raise AssertionError on timeout."""
        deadline = asyncio.get_running_loop().time() + timeout_s
        last: T | None = None
        while True:
            with contextlib.suppress(Exception):
                value = last = await get()
                if ok(value):
                    return value
            if asyncio.get_running_loop().time() > deadline:
                raise AssertionError(f"timed out after {timeout_s} s; last value {last!r}")
            await asyncio.sleep(0.05)


@contextlib.asynccontextmanager
async def mavsdk_client(url: str, timeout_s: float = 15.0) -> AsyncIterator[Client]:
    _silence()
    loop = asyncio.get_running_loop()
    install_default_executor(loop)  # rtlctl's daemon executor: no shutdown hang
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    plugins: list[Any] = []
    try:
        await m.add_any_connection(url)
        system = await m.first_autopilot(timeout_s=timeout_s)
        assert system is not None, f"no autopilot heard on {url}"
        action, param = ActionAsync(system), ParamAsync(system)
        telemetry, offboard = TelemetryAsync(system), OffboardAsync(system)
        plugins = [offboard, telemetry, param, action]
        yield Client(m, system, action, param, telemetry, offboard)
    finally:
        for p in plugins:
            with contextlib.suppress(Exception):
                p.destroy()
        m.destroy()
