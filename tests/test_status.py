"""`rtlctl status` end to end: table and --json through the real CLI, MAVSDK and UDP."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SimFactory, SimProcess
from tests.fake_px4 import DEFAULT_PARAMS, fake_px4, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
RTL_PARAMS = {
    "RTL_RETURN_ALT",
    "RTL_DESCEND_ALT",
    "RTL_LAND_DELAY",
    "RTL_MIN_DIST",
    "RTL_CONE_ANG",
    "RTL_LOITER_RAD",
    "NAV_LOITER_RAD",
    "NAV_ACC_RAD",
    "COM_RC_OVERRIDE",
}


def _status(url: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtlctl", "status", "--connect", url, "--timeout", "10", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=90,
    )


def _check_document(doc: dict[str, Any]) -> None:
    assert doc["schema"] == 1
    assert set(doc) >= {
        "vehicle", "state", "position", "home", "distance_to_home_m", "battery", "gps",
        "rtl_params", "rtl_params_missing",
    }
    assert doc["vehicle"]["autopilot"] == "PX4"
    assert doc["vehicle"]["type"] in ("mc", "fw", "vtol")
    assert set(doc["rtl_params"]) | set(doc["rtl_params_missing"]) == RTL_PARAMS
    for p in doc["rtl_params"].values():
        assert p["type"] in ("INT32", "FLOAT")


def test_status_json_against_a_px4_stand_in() -> None:
    port = free_udp_port()
    params = {k: v for k, v in DEFAULT_PARAMS.items() if k != "NAV_LOITER_RAD"}
    with fake_px4(port, params=params):
        result = _status(f"udpin://127.0.0.1:{port}", "--json")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    doc = json.loads(result.stdout)
    _check_document(doc)
    assert doc["vehicle"]["release"] == "1.16.0" and doc["vehicle"]["type"] == "mc"
    assert doc["rtl_params"]["RTL_CONE_ANG"] == {"value": 45, "type": "INT32"}
    assert doc["rtl_params"]["RTL_RETURN_ALT"] == {"value": 30.0, "type": "FLOAT"}
    assert doc["rtl_params_missing"] == ["NAV_LOITER_RAD"]
    assert doc["state"]["mode"] == "HOLD"
    assert doc["gps"] == {"fix_type": 3, "fix": "3D fix", "satellites": 12, "hdop": 0.8}
    assert doc["battery"]["percent"] == 87
    assert doc["distance_to_home_m"] == pytest.approx(75.3, abs=0.5)


def test_status_table_against_a_px4_stand_in() -> None:
    port = free_udp_port()
    with fake_px4(port):
        result = _status(f"udpin://127.0.0.1:{port}")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    for needle in ("PX4 1.16.0", "HOLD", "distance to home", "RTL_RETURN_ALT", "COM_RC_OVERRIDE"):
        assert needle in out


def test_status_json_against_rtlctl_sim(sim: SimProcess) -> None:
    result = _status(sim.connect_url, "--json")
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)
    _check_document(doc)
    assert doc["vehicle"]["release"] == "1.16.0"
    assert doc["rtl_params_missing"] == []
    assert doc["rtl_params"]["RTL_RETURN_ALT"]["value"] == 30.0  # SIH quad boot value
    assert doc["home"] is not None and doc["position"] is not None


def test_status_table_against_rtlctl_sim(sim: SimProcess) -> None:
    result = _status(sim.connect_url)
    assert result.returncode == 0, result.stderr
    assert "PX4 1.16.0" in result.stdout and "RTL_CONE_ANG" in result.stdout


def test_status_sysid_7_on_the_second_gcs_port_over_a_slow_radio(sim_factory: SimFactory) -> None:
    """MAVSDK targets whatever sysid it discovers; the second ground-station port is served too."""
    ports = [free_udp_port(), free_udp_port()]
    sim_factory(sysid=7, gcs_ports=ports, latency_ms=120)
    result = _status(f"udpin://127.0.0.1:{ports[1]}", "--json")
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)
    _check_document(doc)
    assert doc["vehicle"]["sysid"] == 7
    assert doc["rtl_params_missing"] == []  # PARAM_REQUEST_READ addressed to 7 is answered


def test_status_without_gps_shows_no_position_and_unknown_hdop(sim_factory: SimFactory) -> None:
    sim = sim_factory(no_gps=True)
    result = _status(sim.connect_url, "--json")
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["position"] is None and doc["home"] is None and doc["distance_to_home_m"] is None
    assert doc["gps"] == {"fix_type": 0, "fix": "no GPS", "satellites": 0, "hdop": None}
