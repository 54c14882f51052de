"""The one reader of a vehicle's stored destinations: RTL_TYPE, the rally points, the mission.

`return` calls it before the trigger, so it is built for speed on a slow link (issue 17):
- the destination parameter is read by name (one PARAM_REQUEST_READ, decoded straight from the
  PARAM_VALUE: no type probe, no list), at the same time as the first list's count;
- each list is asked for its count (MISSION_REQUEST_LIST → MISSION_COUNT) and its items are
  requested only when the count is not 0; PX4 runs one mission transfer per link at a time
  (mavlink_mission.cpp ignores a second MISSION_REQUEST_LIST while one is open), so the lists
  follow one another, each starting the moment the previous one ended;
- a list the vehicle identifies by an opaque id (MISSION_COUNT.opaque_id, PX4 1.15+) that was
  already read on this vehicle is not downloaded again: the cache is keyed by the connection,
  the system id, the list type and the id, and an id of 0 (or none) is never cached;
- which lists are needed (RTL_TYPE 2/4 read no rally points, 0 no mission) is core's decision
  (`core.planning.needs_*`); a list that cannot be read within the bound becomes a note.

Everything goes through MAVSDK's mavlink_direct (messages as JSON), re-sent every RESEND_S while
unanswered, so 20 % loss costs a resend, not a transfer.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage

from rtlctl.base.paramcodec import ParamEncoding, ParamType
from rtlctl.base.waypoints import MavCmd, Mission, MissionItem, MissionType, RallyPoint
from rtlctl.core.planning import needs_mission, needs_rally_points

RESEND_S = 0.3  # a request unanswered this long is sent again
COPIES = 2  # each (re)send goes out twice: 20 % loss then costs a resend far less often
_AUTOPILOT = 1
_ACK_ACCEPTED = 0
_ACK_CANCELLED = 15
_INT_TYPES = {1, 2, 3, 4, 5, 6}



class ListCache:
    """Lists already read, by (connection, system id, list type, opaque id). An opaque id of 0
    (or none: a vehicle that does not report one) is never cached: it says nothing about the
    content."""

    def __init__(self) -> None:
        self._lists: dict[tuple[str, int, int, int], tuple[Any, ...]] = {}

    def get(self, vehicle: tuple[str, int], mtype: int, opaque_id: int) -> tuple[Any, ...] | None:
        return self._lists.get((*vehicle, mtype, opaque_id)) if opaque_id else None

    def put(self, vehicle: tuple[str, int], mtype: int, opaque_id: int,
            items: tuple[Any, ...]) -> None:
        if opaque_id:
            self._lists[(*vehicle, mtype, opaque_id)] = items

    def forget(self, vehicle: tuple[str, int]) -> None:
        for key in [k for k in self._lists if k[:2] == vehicle]:
            del self._lists[key]


CACHE = ListCache()


@dataclass(frozen=True)
class StoredPlaces:
    """The rally points and mission a vehicle holds, as far as the destination step needs
    them, and the destination parameter's value (None: not read or not there)."""

    rally_points: tuple[RallyPoint, ...] = ()
    mission: Mission | None = None
    notes: tuple[str, ...] = ()
    rtl_type: int | None = None
    from_cache: tuple[str, ...] = field(default_factory=tuple)  # lists not downloaded again


class _Inbox:
    """MAVSDK-thread callbacks → one asyncio.Event per wake-up; messages kept by name."""

    def __init__(self, direct: MavlinkDirect, sysid: int, names: tuple[str, ...]) -> None:
        self._loop = asyncio.get_running_loop()
        self._sysid = sysid
        self.event = asyncio.Event()
        self.got: list[tuple[str, dict[str, Any]]] = []
        self._handles = [direct.subscribe_message(n, self._on) for n in names]
        self._direct = direct

    def _on(self, message: MavlinkMessage, _user: Any) -> None:
        if message.system_id != self._sysid:
            return
        try:
            fields = json.loads(message.fields_json)
        except ValueError:
            return
        with contextlib.suppress(RuntimeError):  # loop already closed
            self._loop.call_soon_threadsafe(self._put, message.message_name, fields)

    def _put(self, name: str, fields: dict[str, Any]) -> None:
        self.got.append((name, fields))
        self.event.set()

    def close(self) -> None:
        for handle in self._handles:
            with contextlib.suppress(Exception):
                self._direct.unsubscribe_message(handle)


class _Link:
    """Requests to one autopilot, each re-sent until its answer (a predicate over the inbox)."""

    def __init__(self, direct: MavlinkDirect, sysid: int, inbox: _Inbox) -> None:
        self.direct, self.sysid, self.inbox = direct, sysid, inbox

    def send(self, name: str, fields: dict[str, Any]) -> None:
        body = {"target_system": self.sysid, "target_component": _AUTOPILOT, **fields}
        with contextlib.suppress(MavlinkDirectError):
            self.direct.send_message(
                MavlinkMessage(name, 0, 0, self.sysid, _AUTOPILOT, json.dumps(body)))

    async def ask(self, name: str, fields: dict[str, Any],
                  answer: Callable[[str, dict[str, Any]], bool], deadline: float
                  ) -> dict[str, Any] | None:
        while time.monotonic() < deadline:
            for _ in range(COPIES):  # every request here is safe to repeat (PX4 answers again)
                self.send(name, fields)
            resend_at = min(deadline, time.monotonic() + RESEND_S)
            while (left := resend_at - time.monotonic()) > 0:
                for i, (got_name, got) in enumerate(self.inbox.got):
                    if answer(got_name, got):
                        del self.inbox.got[: i + 1]
                        return got
                self.inbox.event.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self.inbox.event.wait(), left)
        return None


def _param_answer(wanted: str) -> Callable[[str, dict[str, Any]], bool]:
    def match(name: str, got: dict[str, Any]) -> bool:
        return name == "PARAM_VALUE" and str(got.get("param_id", "")).rstrip("\x00") == wanted
    return match


async def read_param(vehicle: Any, name: str, encoding: ParamEncoding,
                     timeout_s: float) -> float | None:
    """One parameter by name, decoded from its PARAM_VALUE; None when unheard (PX4 does not
    answer for a name it lacks)."""
    direct = MavlinkDirect(vehicle.system._system)
    inbox = _Inbox(direct, vehicle.sysid, ("PARAM_VALUE",))
    try:
        link = _Link(direct, vehicle.sysid, inbox)
        got = await link.ask("PARAM_REQUEST_READ", {"param_id": name, "param_index": -1},
                             _param_answer(name), time.monotonic() + timeout_s)
    finally:
        inbox.close()
        direct.destroy()
    if got is None:
        return None
    ptype = ParamType.INT32 if int(got.get("param_type", 0)) in _INT_TYPES else ParamType.FLOAT
    return float(encoding.decode(float(got["param_value"]), ptype))


class _Lists:
    """The mission protocol's download side, list by list, on one link."""

    def __init__(self, vehicle: Any) -> None:
        self.key = (str(getattr(vehicle, "url", "")), int(vehicle.sysid))
        self.direct = MavlinkDirect(vehicle.system._system)
        self.inbox = _Inbox(self.direct, vehicle.sysid, ("MISSION_COUNT", "MISSION_ITEM_INT"))
        self.link = _Link(self.direct, vehicle.sysid, self.inbox)

    def close(self) -> None:
        self.inbox.close()
        self.direct.destroy()

    async def count(self, mtype: MissionType, deadline: float) -> tuple[int, int]:
        """The list's item count and opaque id (0: none); TimeoutError when unanswered."""
        t = int(mtype)
        got = await self.link.ask(
            "MISSION_REQUEST_LIST", {"mission_type": t},
            lambda n, f: n == "MISSION_COUNT" and int(f.get("mission_type", 0)) == t, deadline)
        if got is None:
            raise TimeoutError
        return int(got.get("count", 0)), int(got.get("opaque_id", 0) or 0)

    async def items(self, mtype: MissionType, count: int, opaque: int,
                    deadline: float) -> tuple[tuple[Any, ...], bool]:
        """The counted list's raw items (JSON fields), and whether they came from the cache.
        A count of 0 ended the transfer already; any other ends here (ACK or cancel)."""
        t = int(mtype)
        if count == 0:
            return (), False
        hit = CACHE.get(self.key, t, opaque)
        if hit is not None:
            self._ack(t, _ACK_CANCELLED)
            return hit, True
        items = []
        for seq in range(count):
            item = await self.link.ask(
                "MISSION_REQUEST_INT", {"seq": seq, "mission_type": t}, _item_answer(t, seq),
                deadline)
            if item is None:
                self._ack(t, _ACK_CANCELLED)
                raise TimeoutError
            items.append(item)
        self._ack(t, _ACK_ACCEPTED)
        CACHE.put(self.key, t, opaque, tuple(items))
        return tuple(items), False

    def drop(self, mtype: MissionType, count: int) -> None:
        """End a counted transfer whose items are not needed after all."""
        if count:
            self._ack(int(mtype), _ACK_CANCELLED)

    def _ack(self, mtype: int, result: int) -> None:
        self.link.send("MISSION_ACK", {"type": result, "mission_type": mtype})


def _item_answer(mtype: int, seq: int) -> Callable[[str, dict[str, Any]], bool]:
    def match(name: str, got: dict[str, Any]) -> bool:
        return (name == "MISSION_ITEM_INT" and int(got.get("seq", -1)) == seq
                and int(got.get("mission_type", 0)) == mtype)
    return match


def _rally(items: tuple[Any, ...]) -> tuple[RallyPoint, ...]:
    return tuple(RallyPoint(int(i["x"]) * 1e-7, int(i["y"]) * 1e-7, float(i["z"]),
                            int(i["frame"])) for i in items
                 if int(i.get("command", MavCmd.NAV_RALLY_POINT)) == MavCmd.NAV_RALLY_POINT)


def _mission(items: tuple[Any, ...]) -> Mission:
    return Mission(tuple(
        MissionItem(seq, int(i["command"]), int(i["frame"]), int(i["x"]) * 1e-7,
                    int(i["y"]) * 1e-7, float(i["z"]),
                    (float(i["param1"]), float(i["param2"]), float(i["param3"]),
                     float(i["param4"])), bool(i.get("autocontinue", 1)))
        for seq, i in enumerate(items)))


async def read_stored_places(
    vehicle: Any, timeout_s: float, *, rtl_type: int | None = None,
    param: str | None = None, encoding: ParamEncoding | None = None, limit_s: float = 10.0,
) -> StoredPlaces:
    """The stored destinations Return considers, read as fast as the protocol allows.

    `rtl_type`: already known (the lists it implies are read); else `param` (PX4's RTL_TYPE)
    is read by name beside the first list; neither: the rally points only (ArduCopter).
    A list that cannot be read within min(timeout_s, limit_s) becomes a note: the plan then
    says it assumed none.
    """
    limit = min(timeout_s, limit_s)
    deadline = time.monotonic() + limit
    param_task: asyncio.Task[float | None] | None = None
    if rtl_type is None and param is not None and encoding is not None:
        param_task = asyncio.create_task(read_param(vehicle, param, encoding, limit))
    lists = _Lists(vehicle)
    notes: list[str] = []
    cached: list[str] = []
    rally: tuple[Any, ...] = ()
    mission: tuple[Any, ...] | None = None
    try:
        # The rally count goes out beside RTL_TYPE; its items only once RTL_TYPE wants them.
        rally_count: tuple[int, int] | None = None
        if rtl_type is None or needs_rally_points(rtl_type):
            rally_count = await _noted(lists.count(MissionType.RALLY, deadline), notes,
                                       "the rally points", limit)
        if param_task is not None:
            value = await param_task
            rtl_type = None if value is None else round(value)
        if rally_count is not None:
            if rtl_type is None or needs_rally_points(rtl_type):
                got = await _noted(lists.items(MissionType.RALLY, *rally_count, deadline),
                                   notes, "the rally points", limit)
                if got is not None:
                    rally = got[0]
                    cached += ["rally points"] if got[1] else []
            else:
                lists.drop(MissionType.RALLY, rally_count[0])
        if rtl_type is not None and needs_mission(rtl_type):
            mission = await _whole_list(lists, MissionType.MISSION, deadline, notes, cached,
                                        limit)
    finally:
        lists.close()
        if param_task is not None and not param_task.done():
            param_task.cancel()
    return StoredPlaces(_rally(rally), None if mission is None else _mission(mission),
                        tuple(notes), rtl_type, tuple(cached))


async def _noted(read: Any, notes: list[str], what: str, limit: float) -> Any:
    """`read`'s result, or None and a note when the vehicle did not answer in time."""
    try:
        return await read
    except TimeoutError:
        notes.append(f"could not read {what} (no answer within {limit:g} s); the plan "
                     "assumes none")
        return None


async def _whole_list(lists: _Lists, mtype: MissionType, deadline: float, notes: list[str],
                      cached: list[str], limit: float) -> tuple[Any, ...] | None:
    counted = await _noted(lists.count(mtype, deadline), notes, "the mission", limit)
    if counted is None:
        return None
    count, opaque = counted
    got = await _noted(lists.items(mtype, count, opaque, deadline), notes, "the mission", limit)
    if got is None:
        return None
    cached += ["mission"] if got[1] else []
    return tuple(got[0])


def forget(vehicle: Any) -> None:
    """Drop the cached lists of `vehicle` (after rtlctl itself changed them)."""
    CACHE.forget((str(getattr(vehicle, "url", "")), int(vehicle.sysid)))
