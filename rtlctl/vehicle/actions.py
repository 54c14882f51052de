"""Commands to the vehicle: each is ACCEPTED or raises a one-line RefusedError (why, what to do).

MAVSDK reports a refusal as an ActionResult; PX4's DENIED and TEMPORARILY_REJECTED both arrive as
COMMAND_DENIED (mavsdk4-notes.md). Commands MAVSDK's Action plugin lacks (a plain mode change, a
takeoff to an explicit altitude without touching MIS_TAKEOFF_ALT) go out as COMMAND_LONG through
MavlinkDirect and are mapped the same way from MAV_RESULT.
"""

from __future__ import annotations

import json
import math
from typing import Any

from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage

from rtlctl.base.errors import LinkLostError, RefusedError
from rtlctl.base.snapshot import FlightMode
from rtlctl.vehicle._threads import call_blocking
from rtlctl.vehicle.decode import PX4_MODE_NUMBERS

MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

_MAV_RESULT = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}

_REASONS: dict[str, str] = {
    "UNSUPPORTED": "the autopilot does not support this command; use a firmware that has it",
    "COMMAND_DENIED": "the vehicle denied it in its current state; check its messages and mode",
    "DENIED": "the vehicle denied it in its current state; check its messages and mode",
    "TEMPORARILY_REJECTED": "the vehicle is busy; try again in a moment",
    "COMMAND_DENIED_LANDED_STATE_UNKNOWN": "the vehicle does not know whether it has landed; "
    "wait for a valid landed state",
    "COMMAND_DENIED_NOT_LANDED": "the vehicle is not landed; land first",
    "TIMEOUT": "no acknowledgement from the vehicle; check the link and retry",
    "BUSY": "another command is still in progress; retry when it finishes",
    "VTOL_TRANSITION_SUPPORT_UNKNOWN": "the vehicle has not said whether it can transition; "
    "wait a moment after connecting",
    "NO_VTOL_TRANSITION_SUPPORT": "this vehicle is not a VTOL",
    "PARAMETER_ERROR": "the vehicle rejected the command's values; check them",
    "INVALID_ARGUMENT": "the command's values are invalid; check them",
    "FAILED": "the vehicle tried and failed; check its messages",
    "CANCELLED": "the vehicle cancelled it",
    "UNKNOWN": "the vehicle gave no usable reason; check its messages",
}

_LINK_RESULTS = {"NO_SYSTEM", "CONNECTION_ERROR"}


class CommandRefusedError(RefusedError):
    """A RefusedError that also carries the result name, so callers can branch on it."""

    def __init__(self, message: str, result: str) -> None:
        super().__init__(message)
        self.result = result


def refusal(what: str, result: str) -> RefusedError | LinkLostError:
    if result in _LINK_RESULTS:
        return LinkLostError(f"{what} not sent: the vehicle is not connected; check the link")
    reason = _REASONS.get(result, _REASONS["UNKNOWN"])
    return CommandRefusedError(f"{what} refused ({result}): {reason}.", result)


async def run_action(plugin: Action, what: str, method: str, *args: Any) -> None:
    try:
        await call_blocking(getattr(plugin, method), *args)
    except ActionError as exc:
        raise refusal(what, exc.result.name) from None


async def send_command_long(
    direct: MavlinkDirect,
    sysid: int,
    what: str,
    command: int,
    params: tuple[float, ...],
) -> None:
    """COMMAND_LONG with MAVSDK's retransmission; returns only on MAV_RESULT_ACCEPTED."""
    full = [*params, *([0.0] * (7 - len(params)))]
    fields: dict[str, float] = {
        "target_system": sysid,
        "target_component": 1,
        "command": command,
        "confirmation": 0,
    }
    for i, value in enumerate(full, start=1):
        if not math.isfinite(value):
            # libmav's JSON has no NaN (measured: INVALID_FIELD), so callers pass real values.
            raise ValueError(f"COMMAND_LONG param{i} must be finite, got {value}")
        fields[f"param{i}"] = value
    message = MavlinkMessage("COMMAND_LONG", 0, 0, sysid, 1, json.dumps(fields))
    try:
        ack = await call_blocking(direct.send_command, message)
    except MavlinkDirectError as exc:
        raise refusal(what, exc.result.name) from None
    try:
        result = int(json.loads(ack.fields_json).get("result", -1))
    except (ValueError, TypeError):
        result = -1
    if result != 0:
        raise refusal(what, _MAV_RESULT.get(result, "UNKNOWN"))


async def set_mode(direct: MavlinkDirect, sysid: int, mode: FlightMode) -> None:
    if mode not in PX4_MODE_NUMBERS:
        raise ValueError(f"rtlctl cannot request mode {mode.value}")
    main, sub = PX4_MODE_NUMBERS[mode]
    await send_command_long(
        direct,
        sysid,
        f"switch to {mode.value}",
        MAV_CMD_DO_SET_MODE,
        (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)),
    )


async def set_custom_mode(direct: MavlinkDirect, sysid: int, name: str, custom_mode: int) -> None:
    """DO_SET_MODE with an autopilot's own custom_mode (ArduCopter's LOITER, say)."""
    await send_command_long(
        direct, sysid, f"switch to {name}", MAV_CMD_DO_SET_MODE,
        (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode)),
    )


async def takeoff_to(
    direct: MavlinkDirect,
    sysid: int,
    lat_deg: float,
    lon_deg: float,
    alt_amsl_m: float,
    yaw_deg: float,
) -> None:
    """NAV_TAKEOFF with an explicit AMSL param7 (PX4), leaving MIS_TAKEOFF_ALT untouched.

    MavlinkDirect cannot send NaN ("unset"), so the current position and heading are sent
    explicitly (as float32 in COMMAND_LONG: about 0.5 m of horizontal rounding).
    """
    await send_command_long(
        direct,
        sysid,
        "takeoff",
        MAV_CMD_NAV_TAKEOFF,
        (0.0, 0.0, 0.0, yaw_deg, lat_deg, lon_deg, alt_amsl_m),
    )
