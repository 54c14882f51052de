"""Fault hooks, PX4's parameter edge cases on the wire, persistence and the CLI's shell."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from tests.conftest import REPO, SimProcess, wait_until
from tests.mavsdk_client import mavsdk_client

INT32, REAL32 = 6, 9


def _gcs(sim: SimProcess) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{sim.gcs_port}", source_system=245, source_component=190,
        dialect="common",
    )
    assert conn.wait_heartbeat(timeout=10) is not None
    return conn


def _param_value(conn: mavutil.mavfile, timeout_s: float = 5.0):
    return conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=timeout_s)


def test_param_set_on_the_wire_as_px4_1_16(sim: SimProcess) -> None:
    conn = _gcs(sim)
    try:
        # wrong type (REAL32 for INT32 RTL_CONE_ANG): ignored, echo carries the unchanged value
        conn.mav.param_set_send(1, 1, b"RTL_CONE_ANG", 30.0, REAL32)
        echo = _param_value(conn)
        assert echo.param_id == "RTL_CONE_ANG" and echo.param_type == INT32
        assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 45
        # unknown name: no reply at all — the next PARAM_VALUE is for the read that follows it
        conn.mav.param_set_send(1, 1, b"RTL_NOT_A_PARAM", 1.0, REAL32)
        conn.mav.param_request_read_send(1, 1, b"RTL_RETURN_ALT", -1)
        nxt = _param_value(conn)
        assert nxt.param_id == "RTL_RETURN_ALT" and nxt.param_value == 30.0
        # bytewise INT32, out of range: stored as sent
        raw = struct.unpack("<f", struct.pack("<i", 200))[0]
        conn.mav.param_set_send(1, 1, b"RTL_CONE_ANG", raw, INT32)
        echo = _param_value(conn)
        assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 200
        # another system's PARAM_SET is not for us
        conn.mav.param_set_send(7, 1, b"RTL_RETURN_ALT", 99.0, REAL32)
        conn.mav.param_request_read_send(1, 1, b"RTL_RETURN_ALT", -1)
        assert _param_value(conn).param_value == 30.0
    finally:
        conn.close()
    sim.wait_for(r"^param_set RTL_CONE_ANG 30.0 -> ignored")
    sim.wait_for(r"^param_set RTL_CONE_ANG 200 -> stored")


def test_refuse_next_param_echoes_old_value(sim: SimProcess) -> None:
    assert sim.send("refuse-next-param RTL_RETURN_ALT").startswith("ok")
    conn = _gcs(sim)
    try:
        conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 50.0, REAL32)
        assert _param_value(conn).param_value == 30.0
        conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 50.0, REAL32)
        assert _param_value(conn).param_value == 50.0
    finally:
        conn.close()
    sim.wait_for(r"^param_set RTL_RETURN_ALT 50.0 -> refused")


def test_params_file_persists_across_restarts(sim_factory, tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    first = sim_factory(params_file=path)
    assert first.send("param RTL_RETURN_ALT 42") == "param RTL_RETURN_ALT 42.0"
    assert first.send("param RTL_CONE_ANG 25") == "param RTL_CONE_ANG 25"
    first.stop()
    second = sim_factory(params_file=path)
    assert second.param("RTL_RETURN_ALT") == 42.0
    assert second.param("RTL_CONE_ANG") == 25
    assert json.loads(path.read_text())["RTL_CONE_ANG"] == 25


async def test_sticks_take_over_return_but_not_offboard_nor_battery_failsafe(sim_factory) -> None:
    sim = sim_factory(start=(100, 0, 20))
    async with mavsdk_client(sim.connect_url) as c:
        await c.action.return_to_launch()
        wait_until(lambda: sim.state()["mode"] == "AUTO.RTL", 10)
        assert sim.send("sticks") == "ok sticks -> POSCTL"
        assert sim.state()["mode"] == "POSCTL"
        assert sim.send("battery-critical") == "ok battery-critical -> AUTO.RTL"
        assert sim.state()["mode"] == "AUTO.RTL"
        assert sim.send("sticks").startswith("ok sticks -> ignored (critical-battery")
        assert sim.state()["mode"] == "AUTO.RTL"
        await c.wait(c.telemetry.rc_status, lambda rc: rc.is_available, 10)
    sim.wait_for(r"^statustext Failsafe activated: critical battery")


def test_cut_link_stops_heartbeats_then_restores(sim: SimProcess) -> None:
    assert sim.send("cut-link 1.5") == "ok cut-link 1.5"
    before = sim.stats()["sent"]["HEARTBEAT"]
    sim.wait_for(r"^link cut")
    sim.wait_for(r"^link restored", 10)
    links = sim.stats()["links"][0]
    assert links["dropped_out"] > 0 and links["sent"]["HEARTBEAT"] >= before


def test_clear_home_rejects_return_and_gps_degrades(sim_factory) -> None:
    sim = sim_factory(start=(20, 0, 10))
    assert sim.send("gps 2 5 3.5") == "ok gps 2 5 3.5"
    assert sim.state()["gps"] == {"fix": 2, "sats": 5, "hdop": 3.5}
    assert sim.send("clear-home") == "ok clear-home"
    assert sim.state()["home"] is None
    conn = _gcs(sim)
    try:
        conn.mav.command_long_send(1, 1, 176, 0, 1, 4, 5, 0, 0, 0, 0)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack.command == 176 and ack.result == 1  # TEMPORARILY_REJECTED
        assert ack.target_system == 245 and ack.target_component == 190
    finally:
        conn.close()


def test_cli_ctrl_c_exits_0_and_bad_option_exits_2() -> None:
    from tests.conftest import free_udp_port

    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "sim", "--gcs-port", str(free_udp_port())],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.PIPE, text=True,
        cwd=str(REPO),
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()
    assert "connect with --connect udpin://127.0.0.1:" in first
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    bad = subprocess.run(
        [sys.executable, "-m", "rtlctl", "sim", "--vehicle", "boat"],
        capture_output=True, text=True, cwd=str(REPO), timeout=30,
    )
    assert bad.returncode == 2
    assert "--vehicle 'boat'" in bad.stderr and "mc, fw, vtol" in bad.stderr


def test_sticks_in_offboard_need_com_rc_override_bit1() -> None:
    from rtlctl.sim.autopilot import Autopilot
    from rtlctl.sim.config import SimConfig
    from rtlctl.sim.modes import Mode
    from rtlctl.sim.params import ParamStore

    store = ParamStore("mc")
    ap = Autopilot(SimConfig(start=(0, 0, 10)), store, log=lambda _l: None, say=lambda _t, _s: None)
    ap.set_mode(Mode.OFFBOARD)
    assert ap.sticks() == "ignored (COM_RC_OVERRIDE bit1 not set)"
    assert ap.mode is Mode.OFFBOARD
    store.set("COM_RC_OVERRIDE", 2)
    assert ap.sticks() == "POSCTL"
    assert ap.mode is Mode.POSCTL
    ap.set_mode(Mode.HOLD)
    assert ap.sticks() == "ignored (COM_RC_OVERRIDE bit0 not set)"
