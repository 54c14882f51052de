"""Fleets end to end: the real CLI and MAVSDK against `rtlctl sim --fleet N` and pairs of sims.

What the vehicles hold is checked through the sims' own control lines, not through rtlctl.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SimFactory, SimProcess
from tests.ports import READ_COMMANDS, free_udp_port

REPO = Path(__file__).resolve().parents[1]
PROFILE = REPO / "examples" / "profiles" / "default.yaml"
CHECKLIST = Path(__file__).resolve().parent / "data" / "fleet-preflight.yaml"
DEFAULT = {"RTL_RETURN_ALT": 40.0, "RTL_DESCEND_ALT": 15.0, "RTL_LAND_DELAY": 2.0}
BOOT = {"RTL_RETURN_ALT": 30.0, "RTL_DESCEND_ALT": 10.0, "RTL_LAND_DELAY": 0.0}



def rtlctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL, cwd=str(REPO),
                          env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"})


def one_line_error(result: subprocess.CompletedProcess[str]) -> str:
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    return lines[0]


def commands_sent(sim: SimProcess) -> list[str]:
    """The commands and parameter writes the sim logged (without MAVSDK's own discovery)."""
    sent = []
    for line in sim.log_lines():
        text = re.sub(r"^@\d+ ", "", line)
        m = re.match(r"cmd (\S+)", text)
        if (m and m.group(1) not in READ_COMMANDS) or text.startswith("param_set"):
            sent.append(line)
    return sent


def fleet_params(sim: SimProcess) -> dict[int, dict[str, float]]:
    states: dict[str, dict[str, Any]] = json.loads(sim.send("@* state"))
    return {int(k): {n: float(s["params"][n]) for n in DEFAULT} for k, s in states.items()}


# ---------------------------------------------------------------- two sources, one port
def test_two_sims_with_one_sysid_are_refused_before_anything_is_sent(
    sim_factory: SimFactory,
) -> None:
    port = free_udp_port()
    sims = [sim_factory(gcs_ports=[port], speedup=5) for _ in range(2)]
    url = f"udpin://127.0.0.1:{port}"
    for args in (["set-params", str(PROFILE), "--yes"], ["return", "--yes"], ["status"]):
        result = rtlctl(*args, "--connect", url, "--timeout", "5")
        assert result.returncode == 3, (args, result.stderr)
        line = one_line_error(result)
        assert "two sources claim system id 1" in line, line
        assert "boot clock" in line or "two separate MAVLink sequence counters" in line, line
        assert "MAV_SYS_ID" in line
    for sim in sims:
        assert commands_sent(sim) == []
        assert {n: sim.param(n) for n in BOOT} == BOOT


def test_one_vehicle_heard_twice_through_a_loop_is_one_vehicle(sim_factory: SimFactory) -> None:
    """Issue 20: one vehicle over two routes (a loop, redundant radios) is not two vehicles:
    its clock repeats with the same payload, a copy, and never steps back."""
    port = free_udp_port()
    sim = sim_factory(gcs_ports=[port, port], speedup=5)  # two links into one port: a loop
    result = rtlctl("set-params", str(PROFILE), "--yes", "--connect", sim.connect_url)
    assert result.returncode == 0, result.stderr
    assert "two sources" not in result.stderr


def test_two_sims_with_their_own_sysids_are_both_listed(sim_factory: SimFactory) -> None:
    port = free_udp_port()
    sim_factory(gcs_ports=[port], speedup=5)
    sim_factory(gcs_ports=[port], speedup=5, sysid=2)
    url = f"udpin://127.0.0.1:{port}"
    result = rtlctl("status", "--connect", url)
    assert result.returncode == 2
    line = one_line_error(result)
    assert "2 vehicles answered" in line and "system ids 1, 2" in line and "--sysid" in line
    listed = rtlctl("status", "--all", "--json", "--connect", url)
    assert listed.returncode == 0, listed.stderr
    assert [r["vehicle"]["sysid"] for r in json.loads(listed.stdout)] == [1, 2]
    one = rtlctl("status", "--sysid", "2", "--json", "--connect", url)
    assert one.returncode == 0 and json.loads(one.stdout)["vehicle"]["sysid"] == 2
    absent = rtlctl("status", "--sysid", "9", "--connect", url, "--timeout", "2")
    assert absent.returncode == 3
    assert "system 9 not heard" in one_line_error(absent)
    # A one-vehicle command asked for two vehicles says so instead of picking one.
    two = rtlctl("get-params", "--connect", url)
    assert two.returncode == 2 and "system ids 1, 2" in one_line_error(two)
    both = rtlctl("plan", "--all", "--connect", url)
    assert both.returncode == 2 and "one vehicle at a time" in one_line_error(both)


# ---------------------------------------------------------------- set-params --all
@pytest.mark.timeout(240)
def test_set_params_all_to_20_vehicles_with_one_refusing(sim_factory: SimFactory) -> None:
    sim = sim_factory(extra_args=["--fleet", "20"], speedup=1)
    assert sim.send("@7 refuse-next-param RTL_RETURN_ALT").startswith("ok")
    result = rtlctl("set-params", str(PROFILE), "--all", "--yes", "--json",
                    "--connect", sim.connect_url)
    assert result.returncode == 4, result.stderr
    line = one_line_error(result)
    assert "19 of 20 vehicles applied" in line and "sysid 7 rolled-back" in line
    doc = json.loads(result.stdout)
    assert doc["fleet"] is True and doc["exit_code"] == 4 and not doc["ok"]
    results = {v["sysid"]: v["result"] for v in doc["vehicles"]}
    assert results == {k: ("rolled-back" if k == 7 else "applied") for k in range(1, 21)}
    held = fleet_params(sim)  # read back independently, from the sims themselves
    for sysid, values in held.items():
        assert values == (BOOT if sysid == 7 else DEFAULT), sysid


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--sysid", "1", "--all"], "--sysid and --all"), (["--sysid", "0"], "1..255"),
     (["--sysid", "256"], "1..255")],
)
def test_bad_selections_are_usage_errors(args: list[str], message: str) -> None:
    result = rtlctl("status", *args, "--connect", f"udpin://127.0.0.1:{free_udp_port()}",
                    "--timeout", "1")
    assert result.returncode == 2
    assert message in one_line_error(result)


def test_set_params_all_bad_profile_is_refused_once_before_connecting(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("params:\n  RTL_RETURN_ALT: 60m\n")
    result = rtlctl("set-params", str(bad), "--all", "--yes", "--connect",
                    f"udpin://127.0.0.1:{free_udp_port()}", "--timeout", "1")
    assert result.returncode == 2
    assert "RTL_RETURN_ALT" in one_line_error(result)


# ---------------------------------------------------------------- status --all, check --all
def test_status_all_one_row_per_vehicle(sim_factory: SimFactory) -> None:
    sim = sim_factory(extra_args=["--fleet", "5", "--spread", "ring:60"], speedup=5)
    table = rtlctl("status", "--all", "--connect", sim.connect_url)
    assert table.returncode == 0, table.stderr
    rows = [ln.split() for ln in table.stdout.splitlines() if re.match(r"^\s*\d+\s+mc\s", ln)]
    assert [int(r[0]) for r in rows] == [1, 2, 3, 4, 5]
    assert all(len(ln) <= 80 for ln in table.stdout.splitlines())
    assert all(r[3:6] == ["HOLD", "in", "air"] and r[9] == "3D/12" for r in rows), rows
    doc = json.loads(rtlctl("status", "--all", "--json", "--connect", sim.connect_url).stdout)
    assert isinstance(doc, list) and [d["vehicle"]["sysid"] for d in doc] == [1, 2, 3, 4, 5]
    assert all(55 < d["distance_to_home_m"] < 65 for d in doc)
    several = rtlctl("status", "--connect", sim.connect_url)
    assert several.returncode == 2 and "1, 2, 3, 4, 5" in one_line_error(several)


def test_check_all_per_vehicle_results_and_junit(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory(extra_args=["--fleet", "3"], speedup=5)
    assert sim.send("@2 battery 20").startswith("ok")
    junit = tmp_path / "fleet.xml"
    result = rtlctl("check", str(CHECKLIST), "--all", "--yes", "--junit", str(junit),
                    "--connect", sim.connect_url)
    assert result.returncode == 1, result.stderr
    out = result.stdout.splitlines()
    assert any(re.match(r"^\[2\] ✘\s+3\. battery", ln) for ln in out), result.stdout
    assert not any(re.match(r"^\[[13]\] ✘", ln) for ln in out)
    assert out[-1] == "FAIL: Fleet preflight: sysid 2 failed (of 3 vehicles)"
    suites = ET.parse(junit).getroot()
    assert suites.tag == "testsuites"
    assert [(s.get("name"), s.get("failures")) for s in suites] == [
        ("Fleet preflight sysid 1", "0"), ("Fleet preflight sysid 2", "1"),
        ("Fleet preflight sysid 3", "0")]
    assert sim.send("@2 battery 90").startswith("ok")
    ok = rtlctl("check", str(CHECKLIST), "--all", "--yes", "--json", "--connect",
                sim.connect_url)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    doc = json.loads(ok.stdout)
    assert doc["status"] == "pass" and [v["sysid"] for v in doc["vehicles"]] == [1, 2, 3]
    assert all(v["status"] == "pass" for v in doc["vehicles"])


def test_set_params_on_one_sysid_then_diff_all(sim_factory: SimFactory) -> None:
    sim = sim_factory(extra_args=["--fleet", "3"], speedup=5)
    one = rtlctl("set-params", str(PROFILE), "--sysid", "3", "--yes", "--json",
                 "--connect", sim.connect_url)
    assert one.returncode == 0, one.stderr
    assert json.loads(one.stdout)["vehicle"]["sysid"] == 3
    assert fleet_params(sim) == {1: BOOT, 2: BOOT, 3: DEFAULT}
    diff = rtlctl("diff", str(PROFILE), "--all", "--connect", sim.connect_url)
    assert diff.returncode == 1, diff.stderr
    lines = diff.stdout.splitlines()
    assert "sysid 3: matches the profile" in lines
    assert lines[-1] == "2 of 3 vehicles differ (sysid 1, 2)"
    two = rtlctl("diff", str(PROFILE), "--sysid", "3", "--sysid", "1", "--json",
                 "--connect", sim.connect_url)
    assert two.returncode == 1
    doc = json.loads(two.stdout)
    assert [(v["sysid"], v["differs"]) for v in doc["vehicles"]] == [(3, False), (1, True)]
