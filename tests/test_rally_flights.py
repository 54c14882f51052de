"""Must-show flights of issue 10: `plan`, `return` and the fallback against `rtlctl sim` over UDP,
with rally points and missions put on the sim by its control port or by plain pymavlink.

Few and fast (high speedup); the rule matrix (the 10 m rule per release among it) flies
in-process in test_sim_destination.py.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rtlctl.core.returnlogic import offset_deg
from tests.conftest import SimFactory, SimProcess, wait_until
from tests.mission_raw_gcs import RawGcs, rally_item

HOME = (47.397742, 8.545594, 488.0)


def rtlctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtlctl", *args], capture_output=True, text=True, timeout=timeout
    )


def ll(north_m: float, east_m: float) -> tuple[float, float]:
    return offset_deg(HOME[0], HOME[1], north_m, east_m)


def seed_rally(sim: SimProcess, *points: tuple[float, float, float, int]) -> None:
    """Rally points (N, E, ALT, FRAME) from home, through the sim's control port."""
    text = ";".join(f"{ll(n, e)[0]:.8f},{ll(n, e)[1]:.8f},{a:g},{f}" for n, e, a, f in points)
    assert sim.send(f"rally {text}").startswith("{")


def plan_json(sim: SimProcess) -> dict[str, Any]:
    proc = rtlctl("plan", "--connect", sim.connect_url, "--json")
    assert proc.returncode == 0, proc.stderr
    return dict(json.loads(proc.stdout))


def _mode_change(line: str) -> bool:
    """A log line of the sim saying a mode was asked for or entered (Return was sent)."""
    return "DO_SET_MODE" in line or line.startswith("mode ") or "RETURN_TO_LAUNCH" in line


def summary_of(stdout: str) -> dict[str, Any]:
    records: list[dict[str, Any]] = [
        json.loads(line) for line in stdout.splitlines() if line.startswith("{")
    ]
    return next(r for r in records if r.get("event") == "summary")


@pytest.mark.parametrize("vehicle", ["mc", "fw", "vtol"])
def test_two_rally_points_returns_to_the_closer_one(sim_factory: SimFactory, vehicle: str) -> None:
    """Plan names the closer rally point and the altitude against it (20 m above home: +20 m);
    the flight goes there and lands (mc, vtol) or circles it (fw)."""
    start = {"mc": (150, 0, 15), "fw": (1500, 0, 80), "vtol": (200, 0, 30)}[vehicle]
    near = {"mc": (90, 40), "fw": (400, 0), "vtol": (120, 60)}[vehicle]
    sim = sim_factory(vehicle=vehicle, start=start, speedup=10 if vehicle == "mc" else 20)
    params = {"mc": ("RTL_CONE_ANG", "0"), "fw": ("RTL_TYPE", "0"), "vtol": ("RTL_TYPE", "0")}
    sim.send(f"param {params[vehicle][0]} {params[vehicle][1]}")
    if vehicle != "fw":
        sim.send("param RTL_LAND_DELAY 0")
    seed_rally(sim, (-600, 0, 0, 3), (*near, 20, 3))
    report = plan_json(sim)
    dest = report["plan"]["destination"]
    assert (dest["kind"], dest["index"], dest["label"]) == ("rally", 1, "rally point 2")
    assert dest["up_m"] == pytest.approx(20, abs=0.01)
    planned = report["plan"]["return_altitude_above_home_m"]
    assert planned == pytest.approx(report["plan"]["return_altitude_m"] + 20, abs=0.01)

    # fw: RTL_LAND_DELAY -1, it circles the rally point and the watch ends there (exit 0)
    proc = rtlctl("return", "--yes", "--watch", "--json", "--connect", sim.connect_url, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = summary_of(proc.stdout)
    assert summary["destination"] == "rally point 2"
    # the median altitude in RETURN; a plane's is sampled over UDP while it may still be
    # climbing on a loaded machine: PX4's own NAV_FW_ALT_RAD (the in-process flight: 1 m)
    tolerance = 1.0 if vehicle != "fw" else 10.0
    assert summary["cruise_alt_m"] + 20 == pytest.approx(planned, abs=tolerance)
    acc = sim.param("NAV_ACC_RAD")
    if vehicle == "fw":
        radius = sim.param("RTL_LOITER_RAD")
        track: list[tuple[float, float]] = []

        def lapped() -> bool:
            st = sim.state()
            track.append((st["n"], st["e"]))
            return len(track) > 200

        wait_until(lapped, 120, interval_s=0.05)
        # The loiter centre is the middle of the laps' extent, not the samples' centroid: a
        # loaded machine samples unevenly (a stalled poll skips part of a lap), which pulls a
        # centroid off centre, while every lap still passes through its extremes.
        cn = (max(n for n, _ in track) + min(n for n, _ in track)) / 2
        ce = (max(e for _, e in track) + min(e for _, e in track)) / 2
        assert all(abs(math.hypot(n - near[0], e - near[1]) - radius) < 20 for n, e in track)
        # the loiter centre (the middle of many sampled laps) is the rally point
        assert math.hypot(cn - near[0], ce - near[1]) <= acc + 1.0
    else:
        st = sim.state()
        assert math.hypot(st["n"] - near[0], st["e"] - near[1]) <= acc + 1.0
        assert "from home" in summary["result"] and summary["landing_home_distance_m"] > 50


@pytest.mark.parametrize(("release", "index"), [("1.11", 0), ("1.16", 1)])
def test_degree_metric_per_release_in_plan(
    sim_factory: SimFactory, release: str, index: int
) -> None:
    """Rally 1 100 m north of the vehicle, rally 2 80 m east: v1.11's raw degrees pick rally 1."""
    sim = sim_factory(start=(600, 600, 20), speedup=10, px4_version=release)
    seed_rally(sim, (700, 600, 0, 3), (600, 680, 0, 3))
    assert plan_json(sim)["plan"]["destination"]["index"] == index


def test_mission_landing_rtl_type_1_flies_it_as_planned(sim_factory: SimFactory) -> None:
    sim = sim_factory(start=(250, 0, 30), speedup=10)
    sim.send("param RTL_TYPE 1")
    sim.send("param RTL_LAND_DELAY 0")
    appr, land = ll(-60, 500), ll(0, 500)
    sim.send(
        f"mission 22,3,{HOME[0]},{HOME[1]},20;189,2,0,0,0;16,3,{appr[0]:.8f},{appr[1]:.8f},20;"
        f"21,3,{land[0]:.8f},{land[1]:.8f},0"
    )
    dest = plan_json(sim)["plan"]["destination"]
    assert (dest["kind"], dest["path"], dest["landing_items"]) == (
        "mission_land",
        "mission_landing",
        [2, 3],
    )
    proc = rtlctl("return", "--yes", "--watch", "--json", "--connect", sim.connect_url, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = summary_of(proc.stdout)
    assert summary["destination"] == "the mission landing" and summary["warnings"] == []
    st = sim.state()
    assert math.hypot(st["n"] - dest["north_m"], st["e"] - dest["east_m"]) <= (
        sim.param("NAV_ACC_RAD") + 1
    )


def test_frame_6_rally_point_named_refused_and_hovers_when_accepted(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim = sim_factory(start=(150, 0, 20), speedup=10)
    lat, lon = ll(90, 0)
    with RawGcs(sim.gcs_port) as gcs:
        assert gcs.upload([rally_item(lat, lon, 10.0, 6)], mission_type=2) == 0  # ACCEPTED
    proc = rtlctl("plan", "--connect", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    assert "WARNING:         rally point 1 is stored in frame 6" in proc.stdout

    proc = rtlctl("status", "--json", "--connect", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    status = json.loads(proc.stdout)["destination"]
    assert status["unsafe_rally_points"] == [1]
    assert status["hazard"].startswith("rally point 1 is stored in frame 6")
    proc = rtlctl("status", "--connect", sim.connect_url)
    assert "WARNING: rally point 1 is stored in frame 6" in proc.stderr

    checks = tmp_path / "pre.yaml"
    checks.write_text("name: pre\nsteps:\n  - return_available\n  - destination\n")
    proc = rtlctl("check", str(checks), "--yes", "--connect", sim.connect_url)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert proc.stdout.count("rally point 1 is stored in frame 6") >= 2

    mark = sim.mark()
    proc = rtlctl("return", "--yes", "--connect", sim.connect_url)
    assert proc.returncode == 4
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "rally point 1 is stored in frame 6" in err[0]
    assert "--accept-unsafe-destination" in err[0]
    assert "Traceback" not in proc.stderr
    assert not any(_mode_change(ln) for ln in sim.log_lines()[mark:])
    assert sim.state()["mode"] != "AUTO.RTL"

    proc = rtlctl("return", "--yes", "--accept-unsafe-destination", "--connect", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    wait_until(lambda: sim.state()["phase"] == "HOLD", 20)
    before = sim.state()
    wait_until(lambda: sim.state()["sim_time"] > before["sim_time"] + 20, 30)
    after = sim.state()
    assert after["mode"] == "AUTO.RTL" and after["armed"]
    assert math.hypot(after["n"] - 150, after["e"]) < 3 and abs(after["up"] - 20) < 1


@pytest.mark.parametrize("source", ["vehicle", "file"])
def test_fallback_on_no_rtl_lands_at_the_closer_rally_point(
    sim_factory: SimFactory, tmp_path: Path, source: str
) -> None:
    """Rally points read from the vehicle, or given with --rally FILE (an autopilot that cannot
    store them): the fallback says where it goes before it starts, and lands there."""
    sim = sim_factory(start=(150, 0, 15), speedup=20, no_rtl=True)
    sim.send("param RTL_LAND_DELAY 0")
    args = ["return", "--yes", "--watch", "--connect", sim.connect_url]
    if source == "vehicle":
        seed_rally(sim, (-400, 0, 0, 3), (90, 40, 0, 3))
    else:
        path = tmp_path / "rally.yaml"
        path.write_text(
            "points:\n  - {north_m: -400, east_m: 0, up_m: 0}\n"
            "  - {north_m: 90, east_m: 40, up_m: 0}\n"
        )
        args += ["--rally", str(path)]
    proc = rtlctl(*args, timeout=300)
    assert proc.returncode == 0, proc.stderr
    said = proc.stderr.index("the fallback flies to rally point 2")
    assert said < proc.stderr.index("offboard") + 400  # before it flies, with the fallback notes
    wait_until(lambda: not sim.state()["armed"], 60)
    st = sim.state()
    assert math.hypot(st["n"] - 90, st["e"] - 40) <= sim.param("NAV_ACC_RAD") + 1


def test_rtl_type_2_without_mission_is_refused(sim_factory: SimFactory) -> None:
    sim = sim_factory(start=(150, 0, 15), speedup=10)
    sim.send("param RTL_TYPE 2")
    mark = sim.mark()
    proc = rtlctl("return", "--yes", "--connect", sim.connect_url)
    assert proc.returncode == 4
    assert "RTL_TYPE 2 but no mission on the vehicle" in proc.stderr
    assert sim.state()["mode"] != "AUTO.RTL"
    assert not any(_mode_change(ln) for ln in sim.log_lines()[mark:])
