"""An independent ground station on the autopilot's other link (pymavlink, no rtlctl code):
it flies the vehicle out before a test, reads what the vehicle holds, and records what it
actually flew. One reader thread; every wait has a deadline."""

from __future__ import annotations

import math
import os
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

PX4_MAIN_MODES = {"POSCTL": (3, 0), "AUTO.LOITER": (4, 3), "AUTO.RTL": (4, 5),
                  "AUTO.TAKEOFF": (4, 2), "OFFBOARD": (6, 0)}
EARTH_M_PER_DEG = 111_320.0


@dataclass(frozen=True)
class Fix:
    """One GLOBAL_POSITION_INT as received (wall time), metres above home."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    rel_alt_m: float
    ground_speed_m_s: float


def north_east_m(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    return ((lat - lat0) * EARTH_M_PER_DEG,
            (lon - lon0) * EARTH_M_PER_DEG * math.cos(math.radians(lat0)))


def offset(lat0: float, lon0: float, north_m: float, east_m: float) -> tuple[float, float]:
    return (lat0 + north_m / EARTH_M_PER_DEG,
            lon0 + east_m / (EARTH_M_PER_DEG * math.cos(math.radians(lat0))))


class Gcs:
    """pymavlink listening on 127.0.0.1:`port` (where the autopilot's other link sends)."""

    def __init__(self, port: int, sysid: int, timeout_s: float = 60,
                 ask_streams: bool = True) -> None:
        self.sysid = sysid
        self.m: Any = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
        self._cond = threading.Condition()
        self._last: dict[str, Any] = {}
        self._inbox: list[Any] = []
        self.counts: Counter[tuple[int, str]] = Counter()
        self.track: list[Fix] = []
        self.statustexts: list[str] = []
        self.modes: set[int] = set()  # every custom_mode the autopilot's HEARTBEAT carried
        # The vehicle's own clock (time_boot_ms of its ATTITUDE and GLOBAL_POSITION_INT): PX4
        # SITL in lockstep runs slower than the wall on a loaded machine, its streams do not
        self.boot_ms = 0
        self._stop = False
        self._thread = threading.Thread(target=self._read, daemon=True, name="sitl-gcs")
        self._thread.start()
        self.wait_msg("HEARTBEAT", timeout_s)
        if ask_streams and self.autopilot() == 3:  # ArduPilot streams only what a link asks for
            self.ask_streams()

    def ask_streams(self, rate_hz: int = 10) -> None:
        """REQUEST_DATA_STREAM (every stream) until positions come."""
        for _ in range(20):
            self.m.mav.request_data_stream_send(self.sysid, 1, 0, rate_hz, 1)
            with self._cond:
                self._cond.wait_for(lambda: bool(self.track), 0.5)
                if self.track:
                    return
        raise AssertionError("ArduPilot sent no GLOBAL_POSITION_INT after REQUEST_DATA_STREAM")

    # -- reading ------------------------------------------------------------------------
    def _read(self) -> None:
        while not self._stop:
            try:
                msg = self.m.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            src = msg.get_srcSystem()
            with self._cond:
                self.counts[(src, kind)] += 1
                if src != self.sysid:
                    continue
                if kind == "HEARTBEAT":
                    if msg.get_srcComponent() != 1 or msg.autopilot == 8:
                        continue
                    self.modes.add(int(msg.custom_mode))
                self._last[kind] = msg
                if kind in ("ATTITUDE", "GLOBAL_POSITION_INT"):
                    self.boot_ms = max(self.boot_ms, int(msg.time_boot_ms))
                if kind in ("COMMAND_ACK", "PARAM_VALUE") or kind.startswith("MISSION_"):
                    self._inbox.append(msg)
                    del self._inbox[:-200]
                elif kind == "GLOBAL_POSITION_INT":
                    self.track.append(Fix(time.monotonic(), msg.lat / 1e7, msg.lon / 1e7,
                                          msg.alt / 1000, msg.relative_alt / 1000,
                                          math.hypot(msg.vx, msg.vy) / 100))
                elif kind == "STATUSTEXT":
                    self.statustexts.append(msg.text)
                self._cond.notify_all()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        self.m.close()

    def last(self, kind: str) -> Any:
        with self._cond:
            return self._last.get(kind)

    def wait_msg(self, kind: str, timeout_s: float = 10,
                 where: Callable[[Any], bool] = lambda _m: True) -> Any:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                msg = self._last.get(kind)
                if msg is not None and where(msg):
                    return msg
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {kind} as wanted within {timeout_s:g} s; last: "
                                         f"{msg}; statustexts: {self.statustexts[-5:]}")
                self._cond.wait(min(left, 0.2))

    def _take(self, kind: str, where: Callable[[Any], bool], timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for i, msg in enumerate(self._inbox):
                    if msg.get_type() == kind and where(msg):
                        del self._inbox[: i + 1]
                        return msg
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))

    def _clear_inbox(self) -> None:
        with self._cond:
            self._inbox.clear()

    # -- commands -----------------------------------------------------------------------
    def command(self, cmd: int, *params: float, timeout_s: float = 10) -> int:
        """COMMAND_LONG until its COMMAND_ACK (resent each second); the result."""
        p = [*params, *([0.0] * (7 - len(params)))]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._clear_inbox()
            self.m.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
            ack = self._take("COMMAND_ACK", lambda a: a.command == cmd, 1.0)
            if ack is not None and ack.result != 5:  # 5 IN_PROGRESS
                return int(ack.result)
        raise AssertionError(f"no COMMAND_ACK for {cmd} within {timeout_s:g} s")

    def command_int(self, cmd: int, frame: int, p1: float, p2: float, p3: float, p4: float,
                    lat_deg: float, lon_deg: float, alt_m: float, timeout_s: float = 10) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._clear_inbox()
            self.m.mav.command_int_send(self.sysid, 1, frame, cmd, 0, 0, p1, p2, p3, p4,
                                        round(lat_deg * 1e7), round(lon_deg * 1e7), alt_m)
            ack = self._take("COMMAND_ACK", lambda a: a.command == cmd, 1.0)
            if ack is not None and ack.result != 5:
                return int(ack.result)
        raise AssertionError(f"no COMMAND_ACK for {cmd} within {timeout_s:g} s")

    def read_param(self, name: str, timeout_s: float = 10) -> tuple[float, int]:
        """PARAM_REQUEST_READ → (the float field as sent, MAV_PARAM_TYPE)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._clear_inbox()
            self.m.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            msg = self._take("PARAM_VALUE", lambda p: p.param_id == name, 1.0)
            if msg is not None:
                return float(msg.param_value), int(msg.param_type)
        raise AssertionError(f"{name} never read within {timeout_s:g} s")

    def set_param(self, name: str, value: float, param_type: int) -> None:
        """A PARAM_SET in the autopilot's own encoding (PX4 bytewise for INT32, ArduPilot a
        C cast), until the echo carries it."""
        wire = value
        if param_type == 6 and self.autopilot() == 12:
            import struct
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        for _ in range(10):
            self._clear_inbox()
            self.m.mav.param_set_send(self.sysid, 1, name.encode(), wire, param_type)
            msg = self._take("PARAM_VALUE", lambda p: p.param_id == name, 1.0)
            if msg is not None and msg.param_value == wire:
                return
        raise AssertionError(f"{name} = {value} not set")

    def autopilot(self) -> int:
        return int(self.wait_msg("HEARTBEAT").autopilot)

    # -- state --------------------------------------------------------------------------
    def home(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) from HOME_POSITION, asked for until it comes."""
        self._ask_message(242)
        msg = self.wait_msg("HOME_POSITION", 30)
        return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000

    def _ask_message(self, msg_id: int) -> None:
        self.m.mav.command_long_send(self.sysid, 1, 512, 0, msg_id, 0, 0, 0, 0, 0, 0)

    def position(self) -> Fix:
        self.wait_msg("GLOBAL_POSITION_INT", 10)
        with self._cond:
            return self.track[-1]

    def wait_fix(self, what: str, ok: Callable[[Fix], bool], timeout_s: float) -> Fix:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._cond:
                if self.track and ok(self.track[-1]):
                    return self.track[-1]
                self._cond.wait(0.2)
        raise AssertionError(f"vehicle never {what} within {timeout_s:g} s; last "
                             f"{self.track[-1] if self.track else None}; "
                             f"statustexts {self.statustexts[-8:]}")

    def track_since(self, t_s: float) -> list[Fix]:
        with self._cond:
            return [f for f in self.track if f.t_s >= t_s]

    def armed(self) -> bool:
        return bool(self.wait_msg("HEARTBEAT").base_mode & 128)

    def wait_disarmed(self, timeout_s: float) -> None:
        self.wait_msg("HEARTBEAT", timeout_s, lambda h: not h.base_mode & 128)

    def custom_mode(self) -> int:
        return int(self.wait_msg("HEARTBEAT").custom_mode)
