"""A tiny pymavlink PX4 stand-in for adapter tests.

Why not `rtlctl sim`: these tests pin the adapter's own contract (URL handling, discovery, error
mapping, shutdown) and must not depend on the flight model. It answers just enough for MAVSDK to
treat it as a PX4: HEARTBEAT, AUTOPILOT_VERSION, parameters (bytewise INT32), COMMAND_ACK with a
scripted result, and a little telemetry.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

PX4_1_16_0 = 0x011000FF

DEFAULT_PARAMS: dict[str, tuple[float, str]] = {
    "RTL_RETURN_ALT": (30.0, "FLOAT"),
    "RTL_DESCEND_ALT": (10.0, "FLOAT"),
    "RTL_LAND_DELAY": (0.0, "FLOAT"),
    "RTL_MIN_DIST": (10.0, "FLOAT"),
    "RTL_CONE_ANG": (45, "INT32"),
    "RTL_LOITER_RAD": (80.0, "FLOAT"),
    "NAV_LOITER_RAD": (80.0, "FLOAT"),
    "NAV_ACC_RAD": (2.0, "FLOAT"),
    "COM_RC_OVERRIDE": (1, "INT32"),
    "MIS_TAKEOFF_ALT": (2.5, "FLOAT"),
}

HOME = (47.397742, 8.545594, 488.0)


def _encode(value: float, ptype: str) -> float:
    if ptype == "INT32":
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def _decode(raw: float, ptype: str) -> float | int:
    if ptype == "INT32":
        return int(struct.unpack("<i", struct.pack("<f", raw))[0])
    return raw


class FakePx4:
    """Sends to 127.0.0.1:`gcs_port` like PX4 SITL's API link; runs on a daemon thread."""

    def __init__(
        self,
        gcs_port: int,
        *,
        mav_type: int = mavlink.MAV_TYPE_QUADROTOR,
        sysid: int = 1,
        flight_sw_version: int = PX4_1_16_0,
        params: dict[str, tuple[float, str]] | None = None,
        command_results: dict[int, int] | None = None,
        answer_commands: bool = True,
        custom_mode: int = 0x03040000,
        autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
    ) -> None:
        self.gcs_port = gcs_port
        self.mav_type = mav_type
        self.sysid = sysid
        self.flight_sw_version = flight_sw_version
        self.params = dict(DEFAULT_PARAMS if params is None else params)
        self.command_results = dict(command_results or {})
        self.answer_commands = answer_commands
        self.custom_mode = custom_mode
        self.autopilot = autopilot  # e.g. 3: an ArduPilot heartbeat, to test the refusals
        self.param_sets: list[str] = []  # every PARAM_SET's name, in order
        self.armed = False
        self.commands: list[tuple[int, list[float]]] = []
        self.statustexts: list[str] = []
        self._stop = threading.Event()
        self._conn: Any = None
        self._thread: threading.Thread | None = None

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> FakePx4:
        self._conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.gcs_port}",
            source_system=self.sysid,
            source_component=1,
            dialect="common",
        )
        self._thread = threading.Thread(target=self._run, daemon=True, name="fake-px4")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self._conn is not None:
            self._conn.close()

    def say(self, text: str) -> None:
        self.statustexts.append(text)

    # -- loop -----------------------------------------------------------------------------
    def _run(self) -> None:
        mav = self._conn.mav
        next_hb = 0.0
        next_telemetry = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if self.armed:
                    base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                mav.heartbeat_send(
                    self.mav_type,
                    self.autopilot,
                    base,
                    self.custom_mode,
                    mavlink.MAV_STATE_STANDBY,
                )
            if now >= next_telemetry:
                next_telemetry = now + 0.2
                self._send_telemetry()
            while self.statustexts:
                text = self.statustexts.pop(0)
                mav.statustext_send(mavlink.MAV_SEVERITY_INFO, text.encode()[:50])
            msg = self._conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None:
                self._handle(msg)

    def _send_telemetry(self) -> None:
        mav = self._conn.mav
        lat, lon, alt = HOME
        t_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        mav.global_position_int_send(
            t_ms, int(lat * 1e7), int((lon + 0.001) * 1e7), int((alt + 10) * 1000), 10000,
            0, 0, 0, 0,
        )
        mav.home_position_send(
            int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
        )
        mav.sys_status_send(0, 0, 0, 500, 16000, -1, 87, 0, 0, 0, 0, 0, 0)
        mav.battery_status_send(
            0, 0, 0, 2500, [16000] + [65535] * 9, -1, -1, -1, 87
        )
        mav.gps_raw_int_send(
            t_ms * 1000, 3, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 80, 120, 0, 0, 12
        )
        vtol_state = mavlink.MAV_VTOL_STATE_MC if 19 <= self.mav_type <= 25 else 0
        mav.extended_sys_state_send(vtol_state, mavlink.MAV_LANDED_STATE_IN_AIR)

    def _handle(self, msg: Any) -> None:
        mav = self._conn.mav
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_system not in (0, self.sysid):
                return
            params = [msg.param1, msg.param2, msg.param3, msg.param4]
            if kind == "COMMAND_LONG":
                params += [msg.param5, msg.param6, msg.param7]
            else:
                params += [msg.x, msg.y, msg.z]
            self.commands.append((msg.command, params))
            if msg.command in (
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            ):
                if msg.command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or int(
                    msg.param1
                ) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                    self._send_version()
                mav.command_ack_send(
                    msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(),
                    msg.get_srcComponent(),
                )
                return
            if not self.answer_commands:
                return
            result = self.command_results.get(msg.command, mavlink.MAV_RESULT_ACCEPTED)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.armed = params[0] == 1
                if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                    self.custom_mode = (int(params[1]) << 16) | (int(params[2]) << 24)
            mav.command_ack_send(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        elif kind == "PARAM_REQUEST_LIST":
            names = sorted(self.params)
            for i, name in enumerate(names):
                self._send_param(name, i, len(names))
        elif kind == "PARAM_REQUEST_READ":
            names = sorted(self.params)
            name = msg.param_id
            if msg.param_index >= 0 and msg.param_index < len(names):
                name = names[msg.param_index]
            if name in self.params:
                self._send_param(name, names.index(name), len(names))
        elif kind == "PARAM_SET":
            name = msg.param_id
            self.param_sets.append(name)
            if name not in self.params:
                return  # PX4: unknown name gets no reply
            _, ptype = self.params[name]
            sent_type = (
                "INT32" if msg.param_type == mavlink.MAV_PARAM_TYPE_INT32 else "FLOAT"
            )
            if sent_type == ptype:
                self.params[name] = (_decode(msg.param_value, ptype), ptype)
            names = sorted(self.params)
            self._send_param(name, names.index(name), len(names))

    def _send_param(self, name: str, index: int, count: int) -> None:
        value, ptype = self.params[name]
        mtype = mavlink.MAV_PARAM_TYPE_INT32 if ptype == "INT32" else mavlink.MAV_PARAM_TYPE_REAL32
        self._conn.mav.param_value_send(name.encode(), _encode(value, ptype), mtype, count, index)

    def _send_version(self) -> None:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        )
        self._conn.mav.autopilot_version_send(
            caps, self.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0
        )


@contextmanager
def fake_px4(gcs_port: int, **kwargs: Any) -> Iterator[FakePx4]:
    fake = FakePx4(gcs_port, **kwargs).start()
    try:
        yield fake
    finally:
        fake.stop()


def free_udp_port() -> int:
    """The suite's one picker (tests/conftest.py): claimed across workers and runs."""
    from tests.ports import free_udp_port as claimed

    return claimed()


if __name__ == "__main__":  # manual use: python -m tests.fake_px4 PORT
    import sys

    with fake_px4(int(sys.argv[1])) as f:
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
