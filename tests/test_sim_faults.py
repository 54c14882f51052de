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
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil

from rtlctl.sim.config import SimConfig
from tests.conftest import REPO, SimFactory, SimProcess, wait_until
from tests.mavsdk_client import mavsdk_client

INT32, REAL32 = 6, 9


def _gcs(sim: SimProcess) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{sim.gcs_port}", source_system=245, source_component=190,
        dialect="common",
    )
    assert conn.wait_heartbeat(timeout=10) is not None
    return conn


def _param_value(conn: mavutil.mavfile, timeout_s: float = 5.0) -> Any:  # a pymavlink message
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
    """The next write is refused, and so is its retransmission (the same PARAM_SET again: a
    ground station resends one whose echo is late, as rtlctl does under load); another value
    for that parameter is the end of the refusal."""
    assert sim.send("refuse-next-param RTL_RETURN_ALT").startswith("ok")
    conn = _gcs(sim)
    try:
        conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 50.0, REAL32)
        assert _param_value(conn).param_value == 30.0
        conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 50.0, REAL32)
        assert _param_value(conn).param_value == 30.0
        conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 51.0, REAL32)
        assert _param_value(conn).param_value == 51.0
        conn.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 50.0, REAL32)
        assert _param_value(conn).param_value == 50.0
    finally:
        conn.close()
    sim.wait_for(r"^param_set RTL_RETURN_ALT 50.0 -> refused")


def test_params_file_persists_across_restarts(sim_factory: SimFactory, tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    first = sim_factory(params_file=path)
    assert first.send("param RTL_RETURN_ALT 42") == "param RTL_RETURN_ALT 42.0"
    assert first.send("param RTL_CONE_ANG 25") == "param RTL_CONE_ANG 25"
    conn = _gcs(first)  # and a write over MAVLink, as a ground station makes it
    try:
        conn.mav.param_set_send(1, 1, b"RTL_DESCEND_ALT", 12.5, REAL32)
        assert _param_value(conn).param_value == 12.5
    finally:
        conn.close()
    first.stop()
    second = sim_factory(params_file=path)
    assert second.param("RTL_RETURN_ALT") == 42.0
    assert second.param("RTL_CONE_ANG") == 25
    assert second.param("RTL_DESCEND_ALT") == 12.5
    assert json.loads(path.read_text())["RTL_CONE_ANG"] == 25


def test_unusable_params_file_is_exit_2_with_one_line(tmp_path: Path) -> None:
    from rtlctl.sim.params import ParamStore

    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text("{not json")
    for bad, says in ((corrupt, "not valid JSON"), (tmp_path, "is a directory")):
        with pytest.raises(ValueError, match=says):
            ParamStore("mc", 1, bad)
    assert corrupt.read_text() == "{not json"  # never overwritten with the defaults
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "sim", "--params-file", str(corrupt)],
        capture_output=True, text=True, cwd=str(REPO), timeout=30, stdin=subprocess.DEVNULL,
    )
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert str(corrupt) in lines[0] and "delete it" in lines[0]


def test_sysid_option_wins_over_a_stored_mav_sys_id(tmp_path: Path) -> None:
    from rtlctl.sim.params import ParamStore

    path = tmp_path / "params.json"
    ParamStore("mc", 1, path)
    assert ParamStore("mc", 7, path).get("MAV_SYS_ID") == 7


async def test_sticks_take_over_return_but_not_offboard_nor_battery_failsafe(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory(start=(100, 0, 20))
    async with mavsdk_client(sim.connect_url) as c:
        await c.action.return_to_launch()
        wait_until(lambda: sim.state()["mode"] == "AUTO.RTL", 60)
        assert sim.send("sticks") == "ok sticks -> POSCTL"
        assert sim.state()["mode"] == "POSCTL"
        assert sim.send("battery-critical") == "ok battery-critical -> AUTO.RTL"
        assert sim.state()["mode"] == "AUTO.RTL"
        assert sim.send("sticks").startswith("ok sticks -> ignored (critical-battery")
        assert sim.state()["mode"] == "AUTO.RTL"
        await c.wait(c.telemetry.rc_status, lambda rc: rc.is_available, 10)
    sim.wait_for(r"^statustext Failsafe activated: critical battery")


def test_cut_link_silences_the_link_then_restores(sim: SimProcess) -> None:
    """Nothing reaches a GCS while the link is cut (the sim's counters alone cannot show it:
    `sent` counts what the sim tried to send), and heartbeats come back after."""
    conn = _gcs(sim)
    try:
        mark = sim.mark()
        assert sim.send("cut-link 4") == "ok cut-link 4"
        sim.wait_for(r"^link cut", since=mark)
        while conn.recv_match(blocking=False) is not None:
            pass  # sent before the cut
        heard: list[str] = []
        listen_until = time.monotonic() + 1.5  # well inside the 4 s cut
        while time.monotonic() < listen_until:
            msg = conn.recv_match(blocking=True, timeout=0.1)
            if msg is not None:
                heard.append(msg.get_type())
        assert not any(ln.startswith("link restored") for ln in sim.log_lines()[mark:]), (
            "the machine stalled past the cut: nothing was shown")
        assert heard == []
        sim.wait_for(r"^link restored", 15, since=mark)
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
        assert sim.stats()["links"][0]["dropped_out"] > 0
    finally:
        conn.close()


def test_clear_home_rejects_return_and_gps_degrades(sim_factory: SimFactory) -> None:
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
    from tests.ports import free_udp_port

    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "sim", "--gcs-port", str(free_udp_port())],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.PIPE, text=True,
        cwd=str(REPO),
    )
    assert proc.stdout is not None
    first = proc.stdout.readline()
    assert "connect with --connect udpin://127.0.0.1:" in first
    # no wait: the sim sets its SIGINT handler before it prints that line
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


def test_one_sigint_stops_a_background_sim_that_inherited_sigint_ignored() -> None:
    """`rtlctl sim &` in a shell script starts with SIGINT ignored; one SIGINT still stops it."""
    from tests.ports import free_udp_port

    def ignore_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "sim", "--gcs-port", str(free_udp_port())],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        cwd=str(REPO), preexec_fn=ignore_sigint,
    )
    try:
        assert proc.stdout is not None
        assert "connect with" in proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "Traceback" not in err


def test_sticks_in_offboard_need_com_rc_override_bit1() -> None:
    from rtlctl.sim.autopilot import Autopilot
    from rtlctl.sim.config import SimConfig
    from rtlctl.sim.modes import Mode
    from rtlctl.sim.params import ParamStore

    store = ParamStore("mc")
    ap = Autopilot(SimConfig(start=(0, 0, 10)), store, log=lambda _l: None, say=lambda _t, _s: None)
    ap.set_mode(Mode.OFFBOARD)
    assert (ap.sticks(), ap.mode) == ("ignored (COM_RC_OVERRIDE bit1 not set)", Mode.OFFBOARD)
    store.set("COM_RC_OVERRIDE", 2)
    assert (ap.sticks(), ap.mode) == ("POSCTL", Mode.POSCTL)
    ap.set_mode(Mode.HOLD)
    assert ap.sticks() == "ignored (COM_RC_OVERRIDE bit0 not set)"


@pytest.mark.parametrize(
    ("config", "names"),
    [
        (SimConfig(vehicle="boat"), "--vehicle 'boat': expected one of mc, fw, vtol"),
        (SimConfig(px4_version="1.14"), "--px4-version '1.14': expected one of 1.11"),
        (SimConfig(speedup=0.0), "--speedup 0.0: expected"),
        (SimConfig(loss=1.0), "--loss 1.0: expected a fraction in [0, 1)"),
        (SimConfig(latency_ms=-5.0), "--latency -5.0: expected milliseconds"),
        (SimConfig(sysid=300), "--sysid 300: expected 1..255"),
        (SimConfig(gcs_ports=(0,)), "--gcs-port 0: expected 1..65535"),
        (SimConfig(home=(95.0, 8.0, 488.0)), "--home"),
    ],
)
def test_every_bad_sim_option_is_named_with_what_is_accepted(
    config: SimConfig, names: str
) -> None:
    """The CLI prints this one line and exits 2 (shown end to end for --vehicle above)."""
    with pytest.raises(ValueError) as err:
        config.validate()
    assert str(err.value).startswith(names)


def test_bad_triples_name_the_option_and_the_form() -> None:
    from rtlctl.sim.config import parse_triple

    assert parse_triple("1, 2,3.5", "--start") == (1.0, 2.0, 3.5)
    for text in ("1,2", "x,1,2", ""):
        with pytest.raises(ValueError, match=r"--start .*expected three comma-separated numbers"):
            parse_triple(text, "--start")


def _ack(conn: mavutil.mavfile, command: int) -> Any:  # a pymavlink COMMAND_ACK
    while True:
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
        assert ack is not None, f"no COMMAND_ACK for {command}"
        if ack.command == command:
            return ack


def test_autopilot_version_acks_and_message_interval_on_the_wire(sim: SimProcess) -> None:
    from pymavlink.dialects.v20 import common as mav

    conn = _gcs(sim)
    try:
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        version = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=10)
        assert _ack(conn, mav.MAV_CMD_REQUEST_MESSAGE).result == mav.MAV_RESULT_ACCEPTED
        for cap in (
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
            mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
            mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
            mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
            mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        ):
            assert version.capabilities & cap, cap
        assert version.flight_sw_version >> 8 == (1 << 16) | (16 << 8) | 0  # 1.16.0
        assert version.flight_sw_version & 0xFF == 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        # a command PX4 does not know: UNSUPPORTED, still acknowledged
        conn.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert _ack(conn, 31999).result == mav.MAV_RESULT_UNSUPPORTED
        # SET_MESSAGE_INTERVAL -1 stops a stream (counted against another stream, not a clock)
        conn.mav.command_long_send(
            1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mav.MAVLINK_MSG_ID_GPS_RAW_INT, -1,
            0, 0, 0, 0, 0,
        )
        assert _ack(conn, mav.MAV_CMD_SET_MESSAGE_INTERVAL).result == mav.MAV_RESULT_ACCEPTED
        seen = {"GLOBAL_POSITION_INT": 0, "GPS_RAW_INT": 0}
        while seen["GLOBAL_POSITION_INT"] < 20:  # 2 s of a 10 Hz stream; GPS would send 4
            msg = conn.recv_match(type=list(seen), blocking=True, timeout=10)
            assert msg is not None
            seen[msg.get_type()] += 1
        assert seen["GPS_RAW_INT"] == 0
    finally:
        conn.close()


_SIM_IN_PROCESS = """
import os, signal, subprocess, sys, threading, time
from rtlctl.cli import main

def stop_when_running() -> None:
    deadline = time.monotonic() + 60
    while signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        if time.monotonic() > deadline:
            os._exit(9)
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(os.getpid(), signal.SIGTERM)

threading.Thread(target=stop_when_running, daemon=True).start()
try:
    main(["sim", "--gcs-port", sys.argv[1]])
except SystemExit as exc:
    code = exc.code
child = subprocess.run([sys.executable, "-c",
                        "import signal; print(signal.getsignal(signal.SIGINT))"],
                       capture_output=True, text=True).stdout.strip()
print(code, signal.getsignal(signal.SIGINT) is signal.default_int_handler,
      signal.getsignal(signal.SIGTERM) is signal.SIG_DFL, child)
"""


def test_a_sim_run_in_process_puts_the_signal_handlers_back() -> None:
    """Ended in-process, the sim leaves SIGINT/SIGTERM as they were: an ignored SIGINT left
    behind would be inherited by every program the process starts afterwards."""
    from tests.ports import free_udp_port

    proc = subprocess.run(
        [sys.executable, "-c", _SIM_IN_PROCESS, str(free_udp_port())],
        capture_output=True, text=True, cwd=str(REPO), timeout=90, stdin=subprocess.DEVNULL,
    )
    last = proc.stdout.strip().splitlines()[-1]
    assert last == "0 True True <built-in function default_int_handler>", (last, proc.stderr)
