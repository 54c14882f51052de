"""The simulated PX4's mission protocol: the store of missions and rally points, and its server.

Modelled on PX4's `MavlinkMissionManager` (src/modules/mavlink/mavlink_mission.cpp) because the
point of the sim is that MAVSDK's MissionRaw and a plain pymavlink client cannot tell it from
PX4: an upload is MISSION_COUNT → MISSION_REQUEST_INT per item (re-sent every 500 ms of
silence) → MISSION_ITEM_INT → MISSION_ACK; a transfer quiet for 5 s is abandoned with "Operation
timeout" and the previous list kept (PX4 writes into the inactive storage and switches only on
success); MISSION_COUNT 0 and MISSION_CLEAR_ALL clear; too many items is NO_SPACE. Items are
kept exactly as sent, frame included: PX4 stores a rally point in frame 6 as frame 6, and that is
what makes its Return misbehave (px4-reference.md §9), so the sim must not "fix" it.

Handshakes run in wall time (like PX4's link timeouts), whatever the speedup.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from rtlctl.base.waypoints import (
    MavCmd,
    Mission,
    MissionItem,
    MissionType,
    RallyPoint,
)

M = mavlink
RETRY_S = 0.5  # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT (500 ms): re-request the awaited item
PROTOCOL_TIMEOUT_S = 5.0  # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT: give the transfer up
# PX4's storage per list (dataman DM_KEY_*_MAX on a non-constrained build, v1.14+).
MAX_COUNT = {MissionType.MISSION: 2000, MissionType.FENCE: 64, MissionType.RALLY: 32}

_TYPE_NAMES = {MissionType.MISSION: "mission", MissionType.FENCE: "fence",
               MissionType.RALLY: "rally"}
_ACK_NAMES = {
    M.MAV_MISSION_ACCEPTED: "ACCEPTED", M.MAV_MISSION_ERROR: "ERROR",
    M.MAV_MISSION_NO_SPACE: "NO_SPACE", M.MAV_MISSION_DENIED: "DENIED",
    M.MAV_MISSION_INVALID: "INVALID", M.MAV_MISSION_UNSUPPORTED: "UNSUPPORTED",
    M.MAV_MISSION_INVALID_SEQUENCE: "INVALID_SEQUENCE",
    M.MAV_MISSION_OPERATION_CANCELLED: "OPERATION_CANCELLED",
}


def type_name(mission_type: int) -> str:
    try:
        return _TYPE_NAMES[MissionType(mission_type)]
    except ValueError:
        return f"type{mission_type}"


def ack_name(result: int) -> str:
    return _ACK_NAMES.get(result, str(result))


def ack_result(name: str) -> int:
    """MAV_MISSION_RESULT by name (`ERROR`, `DENIED`, …) for the refuse hook."""
    for value, text in _ACK_NAMES.items():
        if text == name.upper():
            return int(value)
    raise ValueError(name)


@dataclass(frozen=True)
class StoredItem:
    """One item exactly as it arrived in MISSION_ITEM_INT (x/y are degE7)."""

    frame: int
    command: int
    x: int = 0
    y: int = 0
    z: float = 0.0
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    current: int = 0
    autocontinue: int = 1

    @classmethod
    def from_message(cls, msg: Any) -> StoredItem:
        if msg.get_type() == "MISSION_ITEM":  # float lat/lon: PX4 converts to its int storage
            x, y = _deg_e7(float(msg.x)), _deg_e7(float(msg.y))
        else:
            x, y = int(msg.x), int(msg.y)
        return cls(
            frame=int(msg.frame), command=int(msg.command), x=x, y=y, z=float(msg.z),
            params=(float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)),
            current=int(msg.current), autocontinue=int(msg.autocontinue),
        )

    def as_rally_point(self) -> RallyPoint:
        return RallyPoint(self.x * 1e-7, self.y * 1e-7, self.z, self.frame)

    def as_mission_item(self, seq: int) -> MissionItem:
        return MissionItem(seq, self.command, self.frame, self.x * 1e-7, self.y * 1e-7, self.z,
                           self.params, bool(self.autocontinue))

    def as_json(self) -> dict[str, object]:
        return {"frame": self.frame, "command": self.command, "lat_deg": self.x * 1e-7,
                "lon_deg": self.y * 1e-7, "alt_m": self.z, "x": self.x, "y": self.y,
                "params": list(self.params)}


_FLAG_FRAMES = {0: 5, 3: 6}  # uploaded frame → the frame PX4 main reports it in


def _deg_e7(deg: float) -> int:
    return round(deg * 1e7)


class MissionStore:
    """The vehicle's lists, as PX4's dataman keeps them. Read by the sim's Return."""

    def __init__(self, relative_flag: bool = False) -> None:
        # PX4 after 1.18 keeps a rally point as a mission item with `altitude_is_relative` and
        # reports it in int mode: frame 3 → 6, frame 0 → 5 (px4-reference.md §10).
        self.relative_flag = relative_flag
        self._items: dict[int, tuple[StoredItem, ...]] = {int(t): () for t in MissionType}

    def items(self, mission_type: int) -> tuple[StoredItem, ...]:
        return self._items.get(int(mission_type), ())

    def replace(self, mission_type: int, items: tuple[StoredItem, ...]) -> None:
        self._items[int(mission_type)] = items

    def clear(self, mission_type: int) -> None:
        if mission_type == M.MAV_MISSION_TYPE_ALL:
            for t in list(self._items):
                self._items[t] = ()
        else:
            self._items[int(mission_type)] = ()

    def as_stored(self, mission_type: int, items: list[StoredItem]) -> list[StoredItem]:
        """What an upload leaves in the store: as sent, or with the relative flag's frames."""
        if not self.relative_flag or int(mission_type) != int(MissionType.RALLY):
            return items
        return [replace(i, frame=_FLAG_FRAMES.get(i.frame, i.frame)) for i in items]

    @property
    def rally(self) -> tuple[RallyPoint, ...]:
        """The rally points as stored (frame as sent: a frame-6 point stays frame 6)."""
        return tuple(i.as_rally_point() for i in self.items(MissionType.RALLY))

    @property
    def mission(self) -> Mission:
        return Mission(tuple(i.as_mission_item(s)
                             for s, i in enumerate(self.items(MissionType.MISSION))))

    def set_rally(self, points: tuple[RallyPoint, ...]) -> None:
        self.replace(MissionType.RALLY, tuple(
            StoredItem(int(p.frame), int(MavCmd.NAV_RALLY_POINT), _deg_e7(p.lat_deg),
                       _deg_e7(p.lon_deg), float(p.alt_m)) for p in points))

    def set_mission(self, items: tuple[MissionItem, ...]) -> None:
        self.replace(MissionType.MISSION, tuple(
            StoredItem(int(i.frame), int(i.command), _deg_e7(i.lat_deg), _deg_e7(i.lon_deg),
                       float(i.alt_m), i.params, 0, int(i.autocontinue)) for i in items))


@dataclass
class _Transfer:
    """The one transfer in progress (PX4 allows one at a time across all its links)."""

    direction: str  # "upload" (GETLIST: we receive) | "download" (SENDLIST: we send)
    link: int
    partner: tuple[int, int]
    mission_type: int
    count: int
    seq: int = 0  # upload: next expected item; download: next item to be requested
    int_mode: bool = True
    last_recv: float = 0.0
    last_sent: float = 0.0
    received: list[StoredItem] | None = None


class MissionServer:
    """PX4's mission manager on the sim's links: handles the MISSION_* messages."""

    def __init__(
        self,
        store: MissionStore,
        *,
        sysid: int,
        reply: Callable[[int, Any], None],
        log: Callable[[str], None],
        say: Callable[[str, int], None] | None = None,
        ack_stray_requests: bool = False,
    ) -> None:
        self.store = store
        self.sysid = sysid
        self._reply = reply
        self._log = log
        self._say = say
        self._ack_stray = ack_stray_requests
        self._t: _Transfer | None = None
        self._refuse_next: int | None = None  # fault hook: ack this instead of storing
        self._corrupt_next = False  # fault hook: store a different value than sent
        self.now = 0.0  # wall clock, set by the simulator before each batch
        self.uploads = 0  # completed or refused MISSION_COUNT handshakes, for tests
        # (partner, type, last seq, result) of the last finished upload, to re-ack a repeat
        self._last_upload: tuple[tuple[int, int], int, int, int] | None = None

    # -- fault hooks -------------------------------------------------------------------------
    def refuse_next_upload(self, result: int = M.MAV_MISSION_ERROR) -> None:
        self._refuse_next = result

    def corrupt_next_upload(self) -> None:
        self._corrupt_next = True

    # -- messages ----------------------------------------------------------------------------
    def handle(self, idx: int, msg: Any) -> None:
        kind = msg.get_type()
        if getattr(msg, "target_component", 0) not in (0, 1, M.MAV_COMP_ID_MISSIONPLANNER):
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_COUNT":
            self._count(idx, src, msg)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(idx, src, msg)
        elif kind == "MISSION_REQUEST_LIST":
            self._request_list(idx, src, msg)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._request(idx, src, msg)
        elif kind == "MISSION_ACK":
            self._ack_in(src, msg)
        elif kind == "MISSION_CLEAR_ALL":
            self._clear_all(idx, src, msg)

    def tick(self, now: float) -> None:
        """Re-request a missing item, or give a silent transfer up (PX4's send() loop)."""
        self.now = now
        t = self._t
        if t is None:
            return
        if t.direction == "upload" and now - t.last_sent > RETRY_S:
            self._request_item(t)
        elif now - t.last_recv > PROTOCOL_TIMEOUT_S:
            what = (f"after {t.seq}/{t.count} items, previous {type_name(t.mission_type)} kept"
                    if t.direction == "upload" else f"after {t.seq}/{t.count} items sent")
            self._log(f"mission_{t.direction} {type_name(t.mission_type)} timeout {what}")
            if self._say is not None:
                self._say("Operation timeout", 2)
            self._t = None

    def _send_ack(self, idx: int, dst: tuple[int, int], result: int, mission_type: int) -> None:
        self._reply(idx, M.MAVLink_mission_ack_message(dst[0], dst[1], result, mission_type))

    def _count(self, idx: int, src: tuple[int, int], msg: Any) -> None:
        mtype, count = int(getattr(msg, "mission_type", 0)), int(msg.count)
        t = self._t
        if t is not None:
            if t.direction == "upload":
                t.last_recv = self.now  # PX4 refreshes its timeout on any MISSION_COUNT here
                if t.partner == src and t.seq == 0:
                    self._request_item(t)  # our first request was lost: ask again
                    return
            self._log(f"mission_count {type_name(mtype)} {count} from {src[0]}/{src[1]} "
                      "-> ERROR (busy)")
            self._send_ack(idx, src, M.MAV_MISSION_ERROR, mtype)
            return
        self.uploads += 1
        self._log(f"mission_count {type_name(mtype)} {count} from {src[0]}/{src[1]}")
        try:
            limit = MAX_COUNT[MissionType(mtype)]
        except ValueError:
            self._finish_upload(idx, src, mtype, M.MAV_MISSION_INVALID, None)
            return
        if count > limit:
            self._finish_upload(idx, src, mtype, M.MAV_MISSION_NO_SPACE, None)
            return
        if count == 0:
            self._finish_upload(idx, src, mtype, M.MAV_MISSION_ACCEPTED, [])
            return
        self._t = _Transfer("upload", idx, src, mtype, count, last_recv=self.now, received=[])
        self._request_item(self._t)

    def _request_item(self, t: _Transfer) -> None:
        cls = M.MAVLink_mission_request_int_message if t.int_mode else (
            M.MAVLink_mission_request_message)
        self._reply(t.link, cls(t.partner[0], t.partner[1], t.seq, t.mission_type))
        t.last_sent = self.now

    def _item(self, idx: int, src: tuple[int, int], msg: Any) -> None:
        t = self._t
        mtype, seq = int(getattr(msg, "mission_type", 0)), int(msg.seq)
        if t is None or t.direction != "upload":
            last = self._last_upload
            if t is None and last is not None and last[0] == src:
                # PX4: the last item again after the final ack (the ack was lost): ack again;
                # any other item without a transfer: "IGN MISSION_ITEM: No transfer", ERROR.
                again = last[1:3] == (mtype, seq)
                self._send_ack(idx, src, last[3] if again else M.MAV_MISSION_ERROR, mtype)
            return
        if src != t.partner:
            return
        if mtype != t.mission_type:
            self._log(f"mission_item {type_name(mtype)} during a {type_name(t.mission_type)} "
                      "upload -> ERROR")
            self._send_ack(idx, src, M.MAV_MISSION_ERROR, t.mission_type)
            return
        t.last_recv = self.now
        t.int_mode = msg.get_type() == "MISSION_ITEM_INT"
        if seq != t.seq:
            return  # not the awaited item: ignored, as PX4 does
        assert t.received is not None
        t.received.append(StoredItem.from_message(msg))
        t.seq += 1
        if t.seq < t.count:
            self._request_item(t)
            return
        self._t = None
        result = M.MAV_MISSION_ACCEPTED
        if self._refuse_next is not None:
            result, self._refuse_next = self._refuse_next, None
        self._finish_upload(idx, src, mtype, result, t.received)

    def _finish_upload(
        self, idx: int, src: tuple[int, int], mtype: int, result: int,
        items: list[StoredItem] | None,
    ) -> None:
        n = len(items) if items is not None else 0
        if result == M.MAV_MISSION_ACCEPTED and items is not None:
            if self._corrupt_next and items:
                self._corrupt_next = False
                last = items[-1]
                items[-1] = replace(last, x=last.x + 1000, z=last.z + 5.0)
                self._log(f"mission_upload {type_name(mtype)} item {n - 1} stored corrupted "
                          "(fault hook)")
            self.store.replace(mtype, tuple(self.store.as_stored(mtype, items)))
            outcome = "stored"
        else:
            outcome = f"kept previous {len(self.store.items(mtype))}"
        self._log(f"mission_upload {type_name(mtype)} {n} -> {ack_name(result)} ({outcome})")
        self._last_upload = (src, mtype, n - 1, result) if n else None
        self._send_ack(idx, src, result, mtype)

    def _request_list(self, idx: int, src: tuple[int, int], msg: Any) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        t = self._t
        if t is not None and t.direction == "download" and t.seq >= t.count:
            self._t = t = None  # finished but the ack was lost: start again
        if t is not None and not (
            t.direction == "download" and t.mission_type == mtype and t.partner == src
        ):
            self._log(f"mission_request_list {type_name(mtype)} -> ignored (busy)")
            return
        count = len(self.store.items(mtype))
        if count > 0:
            self._t = _Transfer("download", idx, src, mtype, count, last_recv=self.now)
        else:
            self._t = None
        self._log(f"mission_request_list {type_name(mtype)} -> {count}")
        self._reply(idx, M.MAVLink_mission_count_message(src[0], src[1], count, mtype))

    def _request(self, idx: int, src: tuple[int, int], msg: Any) -> None:
        t = self._t
        mtype, seq = int(getattr(msg, "mission_type", 0)), int(msg.seq)
        if t is None or t.direction != "download" or src != t.partner:
            if self._ack_stray and t is None:  # ArduPilot: INVALID_SEQUENCE
                self._send_ack(idx, src, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return  # PX4 silently ignores a request outside a transfer
        if mtype != t.mission_type:
            return
        t.last_recv = self.now
        if seq == t.seq and seq < t.count:
            t.seq += 1
        elif seq != t.seq - 1:
            self._t = None
            self._send_ack(idx, src, M.MAV_MISSION_ERROR, mtype)
            return
        items = self.store.items(mtype)
        if seq >= len(items):
            self._t = None
            self._send_ack(idx, src, M.MAV_MISSION_ERROR, mtype)
            return
        self._reply(idx, _item_message(items[seq], seq, src, mtype,
                                       msg.get_type() == "MISSION_REQUEST_INT"))

    def _ack_in(self, src: tuple[int, int], msg: Any) -> None:
        t = self._t
        if t is None or src != t.partner:
            return
        if t.direction == "download" and int(getattr(msg, "mission_type", 0)) == t.mission_type:
            self._log(f"mission_download {type_name(t.mission_type)} {t.seq}/{t.count} -> "
                      f"{ack_name(int(msg.type))}")
            self._t = None
        elif t.direction == "upload" and int(msg.type) == M.MAV_MISSION_OPERATION_CANCELLED:
            self._log(f"mission_upload {type_name(t.mission_type)} cancelled by the GCS")
            self._t = None

    def _clear_all(self, idx: int, src: tuple[int, int], msg: Any) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if self._t is not None:
            self._log(f"mission_clear {type_name(mtype)} -> ignored (busy)")
            return
        self.store.clear(mtype)
        name = "all" if mtype == M.MAV_MISSION_TYPE_ALL else type_name(mtype)
        self._log(f"mission_clear {name} -> ACCEPTED")
        self._send_ack(idx, src, M.MAV_MISSION_ACCEPTED, mtype)


def _item_message(item: StoredItem, seq: int, dst: tuple[int, int], mtype: int,
                  int_mode: bool) -> Any:
    p1, p2, p3, p4 = item.params
    if int_mode:
        return M.MAVLink_mission_item_int_message(
            dst[0], dst[1], seq, item.frame, item.command, item.current, item.autocontinue,
            p1, p2, p3, p4, item.x, item.y, item.z, mtype)
    return M.MAVLink_mission_item_message(
        dst[0], dst[1], seq, item.frame, item.command, item.current, item.autocontinue,
        p1, p2, p3, p4, item.x * 1e-7, item.y * 1e-7, item.z, mtype)


# -- control hooks (the `rally`, `mission`, … lines of rtlctl/sim/control.py) -------------------

CONTROL_HELP = (
    "rally [LAT,LON,ALT,FRAME;...] | rally-clear | mission [CMD,FRAME,LAT,LON,ALT;...] | "
    "mission-clear | refuse-next-mission [RESULT] | corrupt-next-mission"
)
CONTROL_COMMANDS = frozenset(
    {"rally", "rally-clear", "mission", "mission-clear", "refuse-next-mission",
     "corrupt-next-mission"})


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def parse_rally(text: str) -> tuple[RallyPoint, ...]:
    points = []
    for chunk in filter(None, text.split(";")):
        lat, lon, alt, frame = chunk.split(",")
        points.append(RallyPoint(_finite(lat), _finite(lon), _finite(alt), int(frame)))
    return tuple(points)


def parse_mission(text: str) -> tuple[MissionItem, ...]:
    items = []
    for seq, chunk in enumerate(filter(None, text.split(";"))):
        fields = chunk.split(",")
        cmd, frame = int(fields[0]), int(fields[1])
        lat, lon, alt = (_finite(f) for f in fields[2:5])
        extra = [_finite(f) for f in fields[5:9]] + [0.0] * (4 - len(fields[5:9]))
        items.append(MissionItem(seq, cmd, frame, lat, lon, alt,
                                 (extra[0], extra[1], extra[2], extra[3])))
    return tuple(items)


def run_control(server: MissionServer, cmd: str, args: list[str]) -> str:
    """One control line about the lists; replies `ok …`, `error …` or JSON."""
    store = server.store
    if cmd == "rally":
        if args:
            store.set_rally(parse_rally(args[0]))
        return json.dumps({"rally": [i.as_json() for i in store.items(MissionType.RALLY)]},
                          separators=(",", ":"))
    if cmd == "mission":
        if args:
            store.set_mission(parse_mission(args[0]))
        return json.dumps({"mission": [i.as_json() for i in store.items(MissionType.MISSION)]},
                          separators=(",", ":"))
    if cmd == "rally-clear":
        store.clear(MissionType.RALLY)
        return "ok rally-clear"
    if cmd == "mission-clear":
        store.clear(MissionType.MISSION)
        return "ok mission-clear"
    if cmd == "refuse-next-mission":
        result = ack_result(args[0]) if args else M.MAV_MISSION_ERROR
        server.refuse_next_upload(result)
        return f"ok refuse-next-mission {ack_name(result)}"
    if cmd == "corrupt-next-mission":
        server.corrupt_next_upload()
        return "ok corrupt-next-mission"
    return f"error unknown command {cmd!r}"
