"""Rally points and the mission over MAVSDK's MissionRaw: the vehicle's lists as rtlctl data.

MissionRaw rather than MAVSDK's Mission plugin because the raw items keep what matters here:
the frame exactly as stored (a rally point in frame 6 is a hazard to report, not to normalise
away) and every MAV_CMD (DO_LAND_START, rally points) that the high-level plugin hides.

Latitude and longitude travel as int degE7 (MISSION_ITEM_INT). Failures become rtlctl errors:
no answer → `MissionLinkLostError` (exit 7), anything the vehicle says no to →
`MissionRefusedError` (exit 4), both carrying MAVSDK's result name in `.result`.

Each call makes its own plugin and destroys it afterwards; a call abandoned while MAVSDK still
waits in C keeps its plugin alive (destroying it under a running call is not safe), and the
daemon executor lets the process end regardless (mavsdk4-notes.md pitfall 1).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Awaitable, Callable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage
from mavsdk.plugins.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError

from rtlctl.base.errors import LinkLostError, RefusedError
from rtlctl.base.waypoints import MavCmd, Mission, MissionItem, MissionType, RallyPoint
from rtlctl.vehicle._threads import call_blocking

if TYPE_CHECKING:
    from rtlctl.vehicle.connection import Vehicle

T = TypeVar("T")

_LINK_RESULTS = frozenset({"TIMEOUT", "NO_SYSTEM"})
_REASONS = {
    "DENIED": "the vehicle denied it",
    "ERROR": "the vehicle answered with an error (it may be busy with another transfer)",
    "TOO_MANY_MISSION_ITEMS": "the vehicle has no room for that many items",
    "BUSY": "another mission transfer is still running; retry when it finishes",
    "UNSUPPORTED": "the vehicle does not support this list",
    "INVALID_ARGUMENT": "the vehicle rejected an item's values",
    "INVALID_SEQUENCE": "the transfer got out of step",
    "PROTOCOL_ERROR": "the transfer got out of step",
    "MISSION_TYPE_NOT_CONSISTENT": "an item had the wrong list type (an rtlctl bug)",
    "CURRENT_INVALID": "the mission's current item was invalid (an rtlctl bug)",
    "TRANSFER_CANCELLED": "the transfer was cancelled",
    "INT_MESSAGES_NOT_SUPPORTED": "the vehicle does not speak MISSION_ITEM_INT",
}
_MAV_MISSION_OPERATION_CANCELLED = 15
_MAV_MISSION_RESULT = {1: "ERROR", 4: "NO_SPACE", 14: "DENIED", 15: "OPERATION_CANCELLED"}
_abandoned: list[MissionRaw] = []  # plugins whose call was abandoned: never destroyed under it


class MissionRefusedError(RefusedError):
    def __init__(self, message: str, result: str) -> None:
        super().__init__(message)
        self.result = result


class MissionLinkLostError(LinkLostError):
    def __init__(self, message: str, result: str) -> None:
        super().__init__(message)
        self.result = result


def _error(what: str, exc: MissionRawError) -> RefusedError | LinkLostError:
    result = getattr(exc.result, "name", str(exc.result))
    if result in _LINK_RESULTS:
        return MissionLinkLostError(
            f"{what}: no answer from the vehicle ({result}); check the link and retry", result)
    reason = _REASONS.get(result, "the vehicle gave no usable reason")
    return MissionRefusedError(f"{what}: refused ({result}): {reason}", result)


async def _call(vehicle: Vehicle, what: str, fn: Callable[[MissionRaw], T]) -> T:
    plugin = MissionRaw(vehicle.system._system)
    finished = False
    try:
        result = await call_blocking(fn, plugin)
        finished = True
        return result
    except MissionRawError as exc:
        finished = True
        raise _error(what, exc) from None
    finally:
        if finished:
            plugin.destroy()
        else:
            _abandoned.append(plugin)


def _deg_e7(deg: float) -> int:
    return round(deg * 1e7)


def rally_items(points: Sequence[RallyPoint]) -> list[RawItem]:
    """The MISSION_ITEM_INTs for `points`, frames as given (the caller decides 0 or 3)."""
    return [
        RawItem(seq=i, frame=int(p.frame), command=int(MavCmd.NAV_RALLY_POINT), current=0,
                autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                x=_deg_e7(p.lat_deg), y=_deg_e7(p.lon_deg), z=float(p.alt_m),
                mission_type=int(MissionType.RALLY))
        for i, p in enumerate(points)
    ]


def mission_items(mission: Mission) -> list[RawItem]:
    """MAVSDK wants exactly one current item in a mission: the first."""
    return [
        RawItem(seq=i, frame=int(m.frame), command=int(m.command), current=int(i == 0),
                autocontinue=int(m.autocontinue), param1=m.params[0], param2=m.params[1],
                param3=m.params[2], param4=m.params[3], x=_deg_e7(m.lat_deg),
                y=_deg_e7(m.lon_deg), z=float(m.alt_m), mission_type=int(MissionType.MISSION))
        for i, m in enumerate(mission.items)
    ]


def rally_point_of(item: Any) -> RallyPoint:
    return RallyPoint(int(item.x) * 1e-7, int(item.y) * 1e-7, float(item.z), int(item.frame))


def mission_item_of(seq: int, item: Any) -> MissionItem:
    params = (float(item.param1), float(item.param2), float(item.param3), float(item.param4))
    return MissionItem(seq, int(item.command), int(item.frame), int(item.x) * 1e-7,
                       int(item.y) * 1e-7, float(item.z), params, bool(item.autocontinue))


async def download_rally_points(vehicle: Vehicle) -> tuple[RallyPoint, ...]:
    """The rally points as stored, in order, frames as stored."""
    items = await _call(vehicle, "reading the rally points", lambda p: p.download_rallypoints())
    return tuple(rally_point_of(i) for i in items)


async def download_mission(vehicle: Vehicle) -> Mission:
    """The mission (type 0) as stored; empty when the vehicle has none."""
    try:
        items = await _call(vehicle, "reading the mission", lambda p: p.download_mission())
    except MissionRefusedError as exc:
        if exc.result == "NO_MISSION_AVAILABLE":
            return Mission(())
        raise
    return Mission(tuple(mission_item_of(i, it) for i, it in enumerate(items)))


async def upload_rally_points(vehicle: Vehicle, points: Sequence[RallyPoint]) -> None:
    """Replace the vehicle's rally points with `points` (an empty list clears them).

    Sends the frames given: validating them (0 or 3 only) is the caller's job.
    """
    items = rally_items(points)
    await _call(vehicle, "writing the rally points", lambda p: p.upload_rally_points(items))


async def _send_until_ack(vehicle: Vehicle, name: str, fields: dict[str, Any],
                          mission_type: int, timeout_s: float, resend_s: float) -> int | None:
    """Send one mission-protocol message through MavlinkDirect, re-sent every `resend_s`, until
    the vehicle's MISSION_ACK for `mission_type` (its type) or `timeout_s` (None)."""
    loop = asyncio.get_running_loop()
    direct = MavlinkDirect(vehicle.system._system)
    acked: asyncio.Future[int] = loop.create_future()

    def settle(result: int) -> None:
        if not acked.done():
            acked.set_result(result)

    def on_ack(message: MavlinkMessage, _user: Any) -> None:
        if message.system_id != vehicle.sysid:
            return
        try:
            got = json.loads(message.fields_json)
            mtype, result = int(got.get("mission_type", 0)), int(got["type"])
        except (ValueError, KeyError, TypeError):
            return
        if mtype == mission_type:
            with contextlib.suppress(RuntimeError):  # loop already closed
                loop.call_soon_threadsafe(settle, result)

    handle = direct.subscribe_message("MISSION_ACK", on_ack)
    body = {"target_system": vehicle.sysid, "target_component": 1, **fields,
            "mission_type": mission_type}
    msg = MavlinkMessage(name, 0, 0, vehicle.sysid, 1, json.dumps(body))
    try:
        deadline = loop.time() + timeout_s
        while not acked.done() and loop.time() < deadline:
            with contextlib.suppress(MavlinkDirectError):
                direct.send_message(msg)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(asyncio.shield(acked),
                                       max(0.01, min(resend_s, deadline - loop.time())))
    finally:
        direct.unsubscribe_message(handle)
        direct.destroy()
    return acked.result() if acked.done() else None


async def clear_rally_points(vehicle: Vehicle, timeout_s: float = 10.0) -> None:
    """MISSION_CLEAR_ALL for the rally list (MAVSDK's MissionRaw refuses an empty upload and
    clears only missions), re-sent every second until PX4's MISSION_ACK or `timeout_s`."""
    result = await _send_until_ack(vehicle, "MISSION_CLEAR_ALL", {}, int(MissionType.RALLY),
                                   timeout_s, 1.0)
    if result is None:
        raise MissionLinkLostError(
            f"clearing the rally points: no answer from the vehicle within {timeout_s:g} s; "
            "check the link and retry", "TIMEOUT")
    if result != 0:
        name = _MAV_MISSION_RESULT.get(result, str(result))
        raise MissionRefusedError(f"clearing the rally points: refused ({name})", name)


async def probe_rally_upload_done(vehicle: Vehicle, points: Sequence[RallyPoint],
                                  wait_s: float = 1.5) -> bool:
    """After MAVSDK reported TIMEOUT for an upload: did it complete with only the final ACK
    lost? The last item is sent again; PX4 acks a repeat of the last item of a finished upload
    (and stores it if that was the one it still waited for), ignores an out-of-step one and
    answers ERROR without a transfer (mavlink_mission.cpp). True only on ACCEPTED."""
    if not points:
        return False
    item = rally_items(points)[-1]
    fields = {"seq": item.seq, "frame": item.frame, "command": item.command, "current": 0,
              "autocontinue": 1, "param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": 0.0,
              "x": item.x, "y": item.y, "z": item.z}
    result = await _send_until_ack(vehicle, "MISSION_ITEM_INT", fields, int(MissionType.RALLY),
                                   wait_s, 0.5)
    return result == 0


async def cancel_vehicle_transfer(vehicle: Vehicle, mission_type: int) -> None:
    """MISSION_ACK(OPERATION_CANCELLED) to the vehicle: PX4 drops a transfer it still thinks is
    running with us (one MAVSDK gave up on), instead of answering every new MISSION_COUNT with
    ERROR — and refreshing its own 5 s timeout each time (mavlink_mission.cpp)."""
    direct = MavlinkDirect(vehicle.system._system)
    fields = json.dumps({"target_system": vehicle.sysid, "target_component": 1,
                         "type": _MAV_MISSION_OPERATION_CANCELLED, "mission_type": mission_type})
    try:
        with contextlib.suppress(MavlinkDirectError):
            for _ in range(2):  # a lossy link: twice costs nothing, PX4 ignores a spare one
                direct.send_message(MavlinkMessage("MISSION_ACK", 0, 0, vehicle.sysid, 1, fields))
    finally:
        direct.destroy()


async def upload_mission(vehicle: Vehicle, mission: Mission) -> None:
    items = mission_items(mission)
    await _call(vehicle, "writing the mission", lambda p: p.upload_mission(items))


async def clear_mission(vehicle: Vehicle) -> None:
    await _call(vehicle, "clearing the mission", lambda p: p.clear_mission())


async def with_deadline(coro: Awaitable[T], timeout_s: float, what: str) -> T:
    """Bound a transfer: past `timeout_s` it is a lost link (exit 7), whatever MAVSDK waits."""
    try:
        return await asyncio.wait_for(coro, timeout_s)
    except TimeoutError:
        raise MissionLinkLostError(
            f"{what}: no end to the transfer within {timeout_s:g} s; check the link and retry",
            "TIMEOUT") from None
