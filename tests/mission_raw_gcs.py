"""A plain pymavlink ground station speaking the mission protocol, to check the sim (and what
rtlctl left on it) independently of MAVSDK and of rtlctl's own adapter.

    with RawGcs(sim.gcs_port) as gcs:
        gcs.upload([item(...)], mission_type=2)
        items = gcs.download(2)

Every wait has a deadline; resends follow the mission protocol (re-send the last message when
nothing arrives for `retry_s`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M


@dataclass(frozen=True)
class RawItem:
    frame: int
    command: int
    x: int
    y: int
    z: float
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def rally_item(lat_deg: float, lon_deg: float, alt_m: float, frame: int) -> RawItem:
    return RawItem(frame, 5100, round(lat_deg * 1e7), round(lon_deg * 1e7), alt_m)


class RawGcs:
    def __init__(self, port: int, sysid: int = 246, compid: int = 190) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=sysid, source_component=compid,
            dialect="common",
        )
        self.target = 1

    def __enter__(self) -> RawGcs:
        self.wait_heartbeat()
        return self

    def __exit__(self, *exc: object) -> None:
        self.conn.close()

    def wait_heartbeat(self, timeout_s: float = 10.0) -> None:
        msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s)
        assert msg is not None, "no HEARTBEAT from the sim"
        self.target = msg.get_srcSystem()

    def recv(self, types: list[str], timeout_s: float) -> Any:
        return self.conn.recv_match(type=types, blocking=True, timeout=timeout_s)

    def drain(self) -> None:
        """Drop what is already queued (late requests of an earlier transfer)."""
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def send(self, msg: Any) -> None:
        self.conn.mav.send(msg)

    # -- the three operations -----------------------------------------------------------------
    def upload(self, items: list[RawItem], mission_type: int, timeout_s: float = 15.0,
               retry_s: float = 0.5) -> int:
        """Upload; returns the MISSION_ACK type (raises AssertionError on timeout)."""
        deadline = time.monotonic() + timeout_s
        self.drain()
        count_msg = M.MAVLink_mission_count_message(self.target, 1, len(items), mission_type)
        self.send(count_msg)
        last: Any = count_msg
        while time.monotonic() < deadline:
            msg = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], retry_s)
            if msg is None:
                self.send(last)
                continue
            if msg.get_type() == "MISSION_ACK":
                return int(msg.type)
            seq = int(msg.seq)
            if seq >= len(items) or msg.mission_type != mission_type:
                continue  # a stale request from an earlier transfer
            it = items[seq]
            p1, p2, p3, p4 = it.params
            last = M.MAVLink_mission_item_int_message(
                self.target, 1, seq, it.frame, it.command, 0, 1, p1, p2, p3, p4, it.x, it.y,
                it.z, mission_type)
            self.send(last)
        raise AssertionError("upload: no MISSION_ACK before the deadline")

    def download(self, mission_type: int, timeout_s: float = 15.0,
                 retry_s: float = 0.5) -> list[RawItem]:
        deadline = time.monotonic() + timeout_s
        self.drain()
        req: Any = M.MAVLink_mission_request_list_message(self.target, 1, mission_type)
        self.send(req)
        count: int | None = None
        got: list[RawItem] = []
        while time.monotonic() < deadline:
            msg = self.recv(["MISSION_COUNT", "MISSION_ITEM_INT"], retry_s)
            if msg is None:
                self.send(req)
                continue
            if msg.get_type() == "MISSION_COUNT" and count is None:
                count = int(msg.count)
            elif msg.get_type() == "MISSION_ITEM_INT" and count is not None and \
                    int(msg.seq) == len(got):
                got.append(RawItem(int(msg.frame), int(msg.command), int(msg.x), int(msg.y),
                                   float(msg.z),
                                   (msg.param1, msg.param2, msg.param3, msg.param4)))
            else:
                continue
            if count is not None and len(got) == count:
                self.send(M.MAVLink_mission_ack_message(self.target, 1, 0, mission_type))
                return got
            req = M.MAVLink_mission_request_int_message(self.target, 1, len(got), mission_type)
            self.send(req)
        raise AssertionError(f"download: incomplete before the deadline ({len(got)}/{count})")

    def clear(self, mission_type: int, timeout_s: float = 10.0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.send(M.MAVLink_mission_clear_all_message(self.target, 1, mission_type))
            msg = self.recv(["MISSION_ACK"], 0.5)
            if msg is not None:
                return int(msg.type)
        raise AssertionError("clear: no MISSION_ACK before the deadline")
