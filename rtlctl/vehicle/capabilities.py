"""What the autopilot says it can do, asked without changing anything: its available modes.

PX4 ≥ 1.15 implements MAVLink's standard-modes protocol: MAV_CMD_REQUEST_MESSAGE(435, 0) is
answered with one AVAILABLE_MODES per mode, sent *before* the COMMAND_ACK — so the subscription
must exist before the request goes out. Older PX4 releases deny the request (no such stream).
This is the only read-only way to tell a vehicle without Return from a normal PX4: identity and
parameters look the same.

MAVSDK 4.1's mavlink_direct knows AVAILABLE_MODES (its embedded XML has message 435). The
callback form of the plugin is used (as param_batch.py does), so no async stream is left open at
shutdown (mavsdk4-notes.md pitfall 5); the blocking send_command runs on a daemon thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from dataclasses import dataclass
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage

from rtlctl.vehicle._threads import call_blocking
from rtlctl.vehicle.connection import Vehicle
from rtlctl.vehicle.requests import AUTOPILOT_COMPONENT, MAV_CMD_REQUEST_MESSAGE, command_long

MSG_ID_AVAILABLE_MODES = 435
MAV_RESULT_ACCEPTED = 0
# MAV_STANDARD_MODE 5: SAFE_RECOVERY since MAVLink's Dec 2024 renumbering (PX4 1.16), and
# RETURN_HOME before it (PX4 1.15): "Return" under either name.
STANDARD_MODE_RETURN = 5
PROPERTY_NOT_USER_SELECTABLE = 2
PX4_RTL_CUSTOM_MODE = (4 << 16) | (5 << 24)  # AUTO.RTL
PX4_OFFBOARD_MAIN_MODE = 6
_MAVSDK_AUTOPILOT_PX4 = 1


@dataclass(frozen=True)
class AvailableMode:
    """One AVAILABLE_MODES message, as plain data."""

    index: int  # 1-based mode_index
    number_modes: int
    standard_mode: int  # MAV_STANDARD_MODE; 0 = not a standard mode
    custom_mode: int
    properties: int  # MAV_MODE_PROPERTY bits
    name: str  # empty for standard modes

    @property
    def selectable(self) -> bool:
        return not self.properties & PROPERTY_NOT_USER_SELECTABLE


def parse_available_mode(fields_json: str) -> AvailableMode | None:
    try:
        f = json.loads(fields_json)
        name = f.get("mode_name", "")
        if isinstance(name, list):  # char arrays may arrive as codes
            name = "".join(chr(c) for c in name if c)
        return AvailableMode(
            index=int(f["mode_index"]),
            number_modes=int(f["number_modes"]),
            standard_mode=int(f["standard_mode"]),
            custom_mode=int(f["custom_mode"]),
            properties=int(f.get("properties", 0)),
            name=str(name).rstrip("\x00"),
        )
    except (ValueError, KeyError, TypeError):
        return None


def is_complete(modes: list[AvailableMode]) -> bool:
    return bool(modes) and len(modes) == modes[0].number_modes


def is_return(mode: AvailableMode, px4: bool) -> bool:
    return mode.standard_mode == STANDARD_MODE_RETURN or (
        px4 and mode.custom_mode == PX4_RTL_CUSTOM_MODE
    )


def is_offboard(mode: AvailableMode, px4: bool) -> bool:
    return px4 and (mode.custom_mode >> 16) & 0xFF == PX4_OFFBOARD_MAIN_MODE


def is_px4(vehicle: Vehicle) -> bool:
    return int(vehicle.system._system.autopilot_type()) == _MAVSDK_AUTOPILOT_PX4


class _Collector:
    """AVAILABLE_MODES from the vehicle's autopilot component, keyed by mode_index."""

    def __init__(self, sysid: int, loop: asyncio.AbstractEventLoop) -> None:
        self.sysid = sysid
        self.loop = loop
        self.modes: dict[int, AvailableMode] = {}
        self.changed = asyncio.Event()

    def on_message(self, message: MavlinkMessage, _user: Any) -> None:  # MAVSDK thread
        if message.system_id != self.sysid or message.component_id != AUTOPILOT_COMPONENT:
            return
        mode = parse_available_mode(message.fields_json)
        if mode is not None:
            with contextlib.suppress(RuntimeError):  # loop already closed
                self.loop.call_soon_threadsafe(self._store, mode)

    def _store(self, mode: AvailableMode) -> None:
        self.modes[mode.index] = mode
        self.changed.set()

    def missing(self) -> list[int]:
        if not self.modes:
            return []
        total = next(iter(self.modes.values())).number_modes
        return [i for i in range(1, total + 1) if i not in self.modes]


async def _request(direct: MavlinkDirect, sysid: int, mode_index: int) -> int | None:
    """REQUEST_MESSAGE(AVAILABLE_MODES, mode_index) → the ack's MAV_RESULT, None if no ack."""
    message = command_long(sysid, MAV_CMD_REQUEST_MESSAGE, MSG_ID_AVAILABLE_MODES, mode_index)
    try:
        ack = await call_blocking(direct.send_command, message)
        return int(json.loads(ack.fields_json)["result"])
    except (MavlinkDirectError, ValueError, KeyError, TypeError):
        return None


async def available_modes(vehicle: Vehicle, timeout_s: float = 3.0) -> list[AvailableMode] | None:
    """The autopilot's modes in mode_index order; None if it does not support the protocol
    (request denied/unsupported or never acknowledged). The list may be incomplete (fewer than
    number_modes) if answers were lost and not recovered within `timeout_s`."""
    loop = asyncio.get_running_loop()
    deadline = time.monotonic() + timeout_s
    collector = _Collector(vehicle.sysid, loop)
    direct = MavlinkDirect(vehicle.system._system)
    handle = direct.subscribe_message("AVAILABLE_MODES", collector.on_message)  # before asking
    try:
        result = await asyncio.wait_for(_request(direct, vehicle.sysid, 0), timeout_s)
        while result is None and not collector.modes:  # every ack lost: not a denial, ask again
            result = await asyncio.wait_for(
                _request(direct, vehicle.sysid, 0), max(deadline - time.monotonic(), 0.0)
            )
        if result != MAV_RESULT_ACCEPTED and not collector.modes:
            return None
        while True:
            await asyncio.sleep(0.05)  # let answers already in flight land
            missing = collector.missing()
            if collector.modes and not missing:
                break
            left = deadline - time.monotonic()
            if left <= 0:
                break
            if not collector.modes:
                collector.changed.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(collector.changed.wait(), left)
                continue
            # Lost on the way: ask for each missing one alone, all at once (one round trip,
            # not one per mode — on a lossy radio that is the difference between 1 s and 10 s).
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(
                    asyncio.gather(*(_request(direct, vehicle.sysid, i) for i in missing)),
                    deadline - time.monotonic(),
                )
        return [collector.modes[i] for i in sorted(collector.modes)]
    except TimeoutError:
        return [collector.modes[i] for i in sorted(collector.modes)] or None
    finally:
        with contextlib.suppress(Exception):
            direct.unsubscribe_message(handle)
        with contextlib.suppress(Exception):
            direct.destroy()


async def has_return_mode(vehicle: Vehicle, timeout_s: float = 3.0) -> bool | None:
    """True: Return is listed. False: the complete list lacks it. None: not known (the protocol
    is unsupported, or the list came back incomplete without Return in it)."""
    modes = await available_modes(vehicle, timeout_s)
    if modes is None:
        return None
    px4 = is_px4(vehicle)
    if any(is_return(m, px4) for m in modes):
        return True
    return False if is_complete(modes) else None
