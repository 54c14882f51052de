"""`status` on ArduCopter names the mode as ArduCopter (and Mission Planner) does — LOITER, not
rtlctl's PX4-style HOLD; GUIDED, not OFFBOARD — in the table and in --json; PX4 unchanged."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rtlctl.core.autopilots import ARDUPILOT, PX4
from tests.conftest import SimFactory, wait_until
from tests.ports import free_udp_port
from tests.pymavlink_gcs import gcs

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

REPO = Path(__file__).resolve().parent.parent
MAV_CMD_DO_SET_MODE = 176


def rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_own_mode_names_are_arducopters_and_px4_keeps_rtlctls() -> None:
    assert ARDUPILOT.own_mode_name(5) == "LOITER" and ARDUPILOT.own_mode_name(4) == "GUIDED"
    assert ARDUPILOT.own_mode_name(99) == "mode 99"
    assert PX4.own_mode_name(0x04030000) is None  # PX4: rtlctl's names are PX4's own


@pytest.mark.flight
def test_status_shows_arducopter_mode_names_in_text_and_json(sim_factory: SimFactory) -> None:
    ports = [free_udp_port(), free_udp_port()]
    sim = sim_factory(autopilot="ardupilot", gcs_ports=ports, start=(30.0, 0.0, 15.0),
                      speedup=10)
    doc = json.loads(rtlctl("status", "--json", "--connect", sim.connect_url).stdout)
    assert doc["state"]["mode"] == "LOITER", doc["state"]
    with gcs(ports[1]) as m:
        m.mav.command_long_send(1, 1, MAV_CMD_DO_SET_MODE, 0,
                                mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0, 0, 0,
                                0, 0)
        wait_until(lambda: sim.state()["mode"] == "GUIDED", 60, what="GUIDED")
    doc = json.loads(rtlctl("status", "--json", "--connect", sim.connect_url).stdout)
    assert doc["state"]["mode"] == "GUIDED", doc["state"]
    text = rtlctl("status", "--connect", sim.connect_url)
    assert text.returncode == 0, text.stderr
    mode_rows = [ln for ln in text.stdout.splitlines() if " mode " in f" {ln} "]
    assert any("GUIDED" in ln for ln in mode_rows) and "OFFBOARD" not in text.stdout, mode_rows
