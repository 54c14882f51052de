"""`return --watch --all` on ten simulated vehicles from random starts, with and without
`--separation`, watched by an independent pymavlink observer on a second GCS port.

What the vehicles hold (every parameter, before and after) is read from the sim's own control
lines, not through rtlctl.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SimFactory, SimProcess, wait_until
from tests.fleet_observer import FleetObserver
from tests.ports import free_udp_port

REPO = Path(__file__).resolve().parents[1]
VEHICLES = 10


def rtlctl(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL, cwd=str(REPO))


def all_params(sim: SimProcess) -> dict[int, dict[str, float]]:
    states: dict[str, dict[str, Any]] = json.loads(sim.send("@* state"))
    return {int(k): dict(s["params"]) for k, s in states.items()}


def states(sim: SimProcess) -> dict[int, dict[str, Any]]:
    return {int(k): v for k, v in json.loads(sim.send("@* state")).items()}


def _fleet(sim_factory: SimFactory, seed: int) -> tuple[SimProcess, FleetObserver]:
    observer = FleetObserver()
    try:
        sim = sim_factory(
            speedup=20, gcs_ports=[free_udp_port(), observer.port],
            extra_args=["--fleet", str(VEHICLES), "--spread", "random:300", "--seed", str(seed)],
        )
    except BaseException:
        observer.stop()
        raise
    observer.start()
    wait_until(lambda: len(observer.heard()) == VEHICLES, 15, what="the observer hears all")
    return sim, observer


def _fly(sim: SimProcess, observer: FleetObserver, *extra: str) -> dict[str, Any]:
    before = all_params(sim)
    observer.reset()
    result = rtlctl("return", "--watch", "--all", "--yes", "--json", "--timeout", "15",
                    "--connect", sim.connect_url, *extra)
    records = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    summary = records[-1]
    assert result.returncode == 0, (result.stderr[-3000:], summary)
    assert summary["event"] == "fleet_summary" and summary["exit_code"] == 0
    assert len(summary["vehicles"]) == VEHICLES
    assert all(v["exit_code"] == 0 for v in summary["vehicles"])
    # every vehicle's own lines carry its system id
    assert {r["sysid"] for r in records if r.get("event") == "phase"} == set(range(1, 11))
    final = states(sim)
    assert all(not s["armed"] and s["landed"] and s["up"] < 0.5 for s in final.values()), final
    assert all(s["distance_to_home"] < 3 for s in final.values()), final
    assert all_params(sim) == before  # every parameter afterwards equals its value before
    return {"records": records, "closest": observer.closest, "near": observer.closest_near,
            "air": observer.closest_air}


def _report(what: str, flown: dict[str, Any]) -> None:
    print(f"\n{what}: closest {flown['closest']}\n  within 10 m horizontally: {flown['near']}"
          f"\n  both in the air: {flown['air']}")


@pytest.mark.flight
def test_ten_vehicles_come_home_without_separation(sim_factory: SimFactory,
                                                   tmp_path: Path) -> None:
    sim, observer = _fleet(sim_factory, seed=7)
    try:
        plain = _fly(sim, observer, "--record", str(tmp_path / "flight.csv"))
    finally:
        observer.stop()
    # --record in a fleet: one whole file per vehicle, never ten writers in one file
    for sysid in range(1, VEHICLES + 1):
        rows = (tmp_path / f"flight-sysid{sysid}.csv").read_text().splitlines()
        assert rows[0].startswith("t_s,") and len(rows) > 5, (sysid, rows[:3])
    assert not (tmp_path / "flight.csv").exists()
    _report("without --separation", plain)
    # PX4's own Return sends them all home at one altitude: they meet over their homes, a few
    # metres apart (the observer samples, so its minimum can miss the closest moment: 1.5–4.1 m
    # measured; what matters is that they come well inside the 10 m the stack keeps clear)
    assert plain["air"].distance_m < 10.0


@pytest.mark.flight
def test_ten_vehicles_come_home_stacked_with_separation_5(sim_factory: SimFactory) -> None:
    sim, observer = _fleet(sim_factory, seed=7)
    try:
        stacked = _fly(sim, observer, "--separation", "5")
    finally:
        observer.stop()
    _report("with --separation 5", stacked)
    assert stacked["near"].distance_m >= 4.0 and stacked["air"].distance_m >= 4.0
    schedule = next(r for r in stacked["records"] if r.get("event") == "schedule")
    levels = sorted(s["return_alt_m"] for s in schedule["slots"])
    assert all(b - a >= 5 - 1e-6 for a, b in itertools.pairwise(levels))
    landed = [r["sysid"] for r in stacked["records"] if r.get("event") == "landed"]
    assert landed == [s["sysid"] for s in schedule["slots"]]  # one at a time, lowest first


def _commands(sim: SimProcess) -> list[str]:
    """Mode changes, Land and parameter writes the sim logged (MAVSDK's discovery aside)."""
    return [ln for ln in sim.log_lines()
            if "DO_SET_MODE" in ln or "NAV_LAND" in ln or "param_set" in ln]


@pytest.mark.flight
def test_a_vehicle_that_cannot_return_refuses_all_unless_skipped(sim_factory: SimFactory) -> None:
    sim = sim_factory(speedup=20, extra_args=[
        "--fleet", "3", "--start", "80,0,20", "--start", "0,0,0", "--start", "-60,20,25"])
    # plan --all --separation: read-only, the one on the ground left out of the stack
    planned = rtlctl("plan", "--all", "--separation", "5", "--json", "--connect",
                     sim.connect_url)
    assert planned.returncode == 0, planned.stderr
    schedule = json.loads(planned.stdout)
    assert [s["sysid"] for s in schedule["slots"]] == [1, 3] or \
        sorted(s["sysid"] for s in schedule["slots"]) == [1, 3]
    assert list(schedule["not_returning"]) == ["2"]
    # one cannot return: nothing is sent to any vehicle, exit 4 naming it
    refused = rtlctl("return", "--watch", "--all", "--yes", "--connect", sim.connect_url)
    lines = refused.stderr.strip().splitlines()
    assert refused.returncode == 4 and len(lines) == 1 and "Traceback" not in refused.stderr
    assert "sysid 2" in lines[0] and "--skip-unready" in lines[0]
    assert _commands(sim) == []
    # --skip-unready: the others come home, the skipped one is named and does not count
    done = rtlctl("return", "--watch", "--all", "--yes", "--json", "--skip-unready",
                  "--connect", sim.connect_url)
    summary = json.loads(done.stdout.splitlines()[-1])
    assert done.returncode == 0, done.stderr[-2000:]
    assert {v["sysid"]: (v["exit_code"], v["skipped"]) for v in summary["vehicles"]} == {
        1: (0, False), 2: (4, True), 3: (0, False)}
    assert not [ln for ln in _commands(sim) if ln.startswith("@2 ")]
