"""`rtlctl plan`: offline and against the sim; the value is returnlogic's for the same inputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any, Unpack

import pytest

from rtlctl.base.snapshot import Snapshot
from rtlctl.core.planning import (
    VehicleFacts,
    build_report,
    profile_points,
    report_to_dict,
    start_from_offset,
)
from rtlctl.core.returnlogic import (
    Airframe,
    ReturnParams,
    Rule,
    plan_return,
    return_altitude,
    version_for_release,
)
from rtlctl.ui.planview import render
from tests.conftest import SimFactory
from tests.snapshot_fields import SnapshotChanges

REPO = Path(__file__).resolve().parent.parent
DEFAULT_PROFILE = REPO / "examples" / "profiles" / "default.yaml"


def rtlctl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout)


def plan_json(*args: str) -> dict[str, Any]:
    proc = rtlctl("plan", *args, "--json")
    assert proc.returncode == 0, proc.stderr
    return dict(json.loads(proc.stdout))


def write_profile(tmp_path: Path, **values: float) -> Path:
    path = tmp_path / "p.yaml"
    path.write_text("params:\n" + "".join(f"  {k}: {v:g}\n" for k, v in values.items()))
    return path


# px4-reference.md §1 worked cases: (d, h, changes, ≤1.11, 1.12–1.15, 1.16+)
WORKED = [
    (50, 5, {}, 50, 60, 60),
    (8, 3, {}, 30, 8, 8),
    (8, 3, {"RTL_CONE_ANG": 25}, 30, 17.16, 17.16),
    (1, 0.5, {}, 30, 2, 2),
    (300, 80, {}, 80, 80, 80),
    (8, 3, {"RTL_CONE_ANG": 0}, 30, 60, 60),
    (20, 3, {"RTL_RETURN_ALT": 10, "NAV_ACC_RAD": 10, "RTL_MIN_DIST": 100}, 30, 20, 10),
]


@pytest.mark.parametrize(("d", "h", "changes", "v111", "v115", "v116"), WORKED)
def test_offline_reference_cases(
    d: float, h: float, changes: dict[str, float], v111: float, v115: float, v116: float,
    tmp_path: Path,
) -> None:
    values = {"RTL_RETURN_ALT": 60, "RTL_DESCEND_ALT": 30, "NAV_ACC_RAD": 2, "RTL_MIN_DIST": 10,
              "RTL_CONE_ANG": 45, "RTL_LAND_DELAY": 0, **changes}
    profile = write_profile(tmp_path, **values)
    for rule, want in (("px4-1.11", v111), ("px4-1.15", v115), ("px4-1.16", v116)):
        doc = plan_json("--from", f"{d},0,{h}", "--rule", rule, "--profile", str(profile))
        assert doc["plan"]["return_altitude_m"] == pytest.approx(want, abs=0.01), rule
        assert doc["plan"]["rule"] == rule and doc["offline"] is True


def test_offline_json_matches_returnlogic() -> None:
    doc = plan_json("--from", "120,-50,15", "--rule", "px4-1.15", "--profile",
                    str(DEFAULT_PROFILE))
    params = ReturnParams.from_px4(
        {"RTL_RETURN_ALT": 40, "RTL_DESCEND_ALT": 15, "RTL_LAND_DELAY": 2, "RTL_MIN_DIST": 10,
         "RTL_CONE_ANG": 45, "NAV_LOITER_RAD": 80},
        base=ReturnParams.px4_defaults(Rule.PX4_1_15),
    )
    plan = plan_return(distance_m=130.0, altitude_m=15.0, params=params, rule=Rule.PX4_1_15)
    assert doc["start"]["distance_m"] == pytest.approx(130.0)
    assert doc["plan"]["return_altitude_m"] == pytest.approx(plan.return_alt_m)
    assert [p["phase"] for p in doc["plan"]["phases"]] == [p.value for p in plan.phases]
    assert doc["plan"]["time_estimate_s"] == pytest.approx(plan.time_estimate_s, abs=0.1)
    assert doc["plan"]["ending"] == "land"
    assert doc["param_sources"]["RTL_RETURN_ALT"] == "profile"
    assert doc["fallback"]["same_as_plan"] is True
    assert doc["fallback"]["rule"] == "px4-1.15"


def test_offline_default_rule_is_seed_and_vehicle_from_profile() -> None:
    doc = plan_json("--from", "400,0,40", "--profile", str(REPO / "examples/profiles/plane.yaml"))
    assert doc["plan"]["rule"] == "seed"
    assert doc["plan"]["airframe"] == "fw"
    assert doc["plan"]["ending"] == "circle"
    assert doc["plan"]["holds_forever"] is True


def test_text_view_fits_and_names_the_rule() -> None:
    proc = rtlctl("plan", "--from", "150,0,20", "--rule", "px4-1.16", "--vehicle", "vtol",
                  "--in-fw")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "Return altitude: 60.0 m above home" in out
    assert "px4-1.16 — PX4 ≥ v1.16; chosen by --rule" in out
    assert "TRANSITION" in out and "Fallback:" in out
    assert max(len(line) for line in out.splitlines()) <= 80
    fb = rtlctl("plan", "--from", "150,0,20", "--fallback")
    assert fb.stdout.startswith("Offboard fallback plan") and "seed" in fb.stdout


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--from", "150,0"], "--from '150,0'"),
        (["--from", "a,b,c"], "NORTH,EAST,UP"),
        (["--from", "1,2,-3"], "UP is below home"),
        (["--from", "1,2,3", "--rule", "px4-9"], "--rule 'px4-9'"),
        (["--from", "1,2,3", "--vehicle", "boat"], "--vehicle 'boat'"),
        (["--from", "1,2,3", "--profile", "/nonexistent.yaml"], "no such file"),
        (["--from", "1,2,3", "--in-fw"], "--in-fw only applies"),
        (["--vehicle", "fw"], "offline plans"),
        (["--from", "1,2,inf"], "finite"),
        (["--from", "1,2,3", "--profile", str(REPO / "examples")], "is a directory"),
        (["--from", "1,2,3", "--profile", str(REPO / "examples/checklists/preflight.yaml")],
         "unknown key 'name'"),
    ],
)
def test_bad_input_exit_2_one_line(args: list[str], words: str, tmp_path: Path) -> None:
    proc = rtlctl("plan", *args, "--connect", "udpin://127.0.0.1:9", "--timeout", "0.3")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], proc.stderr


def test_bad_profile_value_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("params:\n  RTL_CONE_ANG: 200\n")
    proc = rtlctl("plan", "--from", "1,2,3", "--profile", str(bad))
    assert proc.returncode == 2
    assert "bad.yaml line 2" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_fallback_differs_when_release_unknown() -> None:
    facts = VehicleFacts("PX4", 0, Airframe.MC)
    report = build_report(
        start=start_from_offset(8, 0, 3), facts=facts, airframe=Airframe.MC,
        in_fixed_wing=False, vehicle_params={"RTL_RETURN_ALT": 60.0}, profile_params=None,
        rule_override=None,
    )
    assert report.rule_choice.rule is Rule.SEED and report.fallback_plan.rule is Rule.SEED
    known = build_report(
        start=start_from_offset(8, 0, 3),
        facts=VehicleFacts("PX4", version_for_release(1, 13), Airframe.MC),
        airframe=Airframe.MC, in_fixed_wing=False, vehicle_params={}, profile_params=None,
        rule_override=Rule.SEED,
    )
    assert known.plan.rule is Rule.SEED
    doc = report_to_dict(report)
    assert doc["vehicle"]["release"] is None
    assert any("Fallback" in line for line in render(report))


def test_profile_points_follow_the_steps() -> None:
    params = ReturnParams(return_alt_m=40, descend_alt_m=15, land_delay_s=2, acc_rad_m=2)
    plan = plan_return(distance_m=150, altitude_m=20, params=params, rule=Rule.PX4_1_16)
    pts = profile_points(plan)
    assert pts[0] == (150, 20) and pts[1] == (150, 40) and pts[2] == (0, 40)
    assert pts[-1] == (0, 0) and (0, 15) in pts
    fw = plan_return(distance_m=400, altitude_m=40, params=ReturnParams(land_delay_s=-1),
                     rule=Rule.PX4_1_16, airframe=Airframe.FW)
    assert profile_points(fw)[-1][0] == pytest.approx(80.0)  # circles at the loiter radius


# ------------------------------------------------------------------- against the sim


def sim_expected(
    state: dict[str, Any], distance_m: float, altitude_m: float, rule: Rule, airframe: Airframe
) -> float:
    params = ReturnParams.from_px4(state["params"], base=ReturnParams.px4_defaults(rule, airframe))
    return return_altitude(distance_m, altitude_m, params, rule,
                           fixed_wing=airframe is Airframe.FW).altitude_m


@pytest.mark.flight
@pytest.mark.parametrize(
    ("vehicle", "version", "start", "rule"),
    [
        ("mc", "1.16", (150, 0, 20), Rule.PX4_1_16),
        ("mc", "1.13", (6, 2, 3), Rule.PX4_1_13),
        ("fw", "1.11", (300, 100, 40), Rule.PX4_1_11),
    ],
)
def test_online_equals_returnlogic(
    sim_factory: SimFactory, vehicle: str, version: str,
    start: tuple[float, float, float], rule: Rule,
) -> None:
    sim = sim_factory(vehicle=vehicle, start=start, px4_version=version, speedup=1)
    proc = rtlctl("plan", "--json", "--connect", sim.connect_url, "--timeout", "10")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    state = sim.state()
    airframe = Airframe(vehicle)
    assert doc["offline"] is False
    assert doc["vehicle"]["release"].startswith(version)
    assert doc["plan"]["rule"] == rule.value
    assert doc["plan"]["airframe"] == vehicle
    assert doc["param_sources"]["RTL_RETURN_ALT"] == "vehicle"
    # A plane keeps flying between the two reads: compare where it was with a margin, and the
    # value with returnlogic's for the start the plan used and the sim's own parameters.
    margin = 30.0 if vehicle == "fw" else 0.5
    assert doc["start"]["distance_m"] == pytest.approx(state["distance_to_home"], abs=margin)
    assert doc["start"]["altitude_m"] == pytest.approx(state["up"], abs=margin)
    want = sim_expected(
        state, doc["start"]["distance_m"], doc["start"]["altitude_m"], rule, airframe
    )
    assert doc["plan"]["return_altitude_m"] == pytest.approx(want, abs=0.01)
    if vehicle == "mc":
        assert doc["plan"]["return_altitude_m"] == pytest.approx(
            sim_expected(state, state["distance_to_home"], state["up"], rule, airframe), abs=0.3
        )
    text = rtlctl("plan", "--connect", sim.connect_url, "--timeout", "10")
    assert text.returncode == 0 and f"the vehicle runs PX4 {version}" in text.stdout


@pytest.mark.flight
def test_online_without_gps_exit_4(sim_factory: SimFactory) -> None:
    sim = sim_factory(no_gps=True)
    proc = rtlctl("plan", "--connect", sim.connect_url, "--timeout", "10")
    assert proc.returncode == 4, proc.stderr
    assert "position" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_no_vehicle_exit_3() -> None:
    proc = rtlctl("plan", "--connect", "udpin://127.0.0.1:9", "--timeout", "0.5")
    assert proc.returncode == 3, proc.stderr


@pytest.mark.parametrize("command", ["check", "plan", "plot"])
def test_check_plan_plot_help_teaches(command: str) -> None:
    """Examples, defaults and exit codes in --help: a crew at the field has no README."""
    proc = subprocess.run([sys.executable, "-m", "rtlctl", command, "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "Examples:" in proc.stdout and f"rtlctl {command} " in proc.stdout
    assert "Exit codes" in proc.stdout and "2 bad" in proc.stdout
    assert "default" in proc.stdout.lower()


def _snapshot(**changes: Unpack[SnapshotChanges]) -> Snapshot:
    from dataclasses import replace

    from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, VtolState
    from rtlctl.core.returnlogic import offset_deg

    home = GeoPoint(47.397742, 8.545594, 488.0)
    lat, lon = offset_deg(home.lat_deg, home.lon_deg, 150.0, 0.0)
    base = Snapshot(
        time_s=0.0, connected=True, position=GeoPoint(lat, lon, 508.0), alt_rel_m=20.0,
        home=home, velocity_ned_m_s=(0.0, 0.0, 0.0), flight_mode=FlightMode.HOLD, armed=True,
        in_air=True, landed_state=LandedState.IN_AIR, vtol_state=VtolState.UNDEFINED,
        battery_percent=95.0, battery_voltage_v=16.4, gps_fix_type=3, satellites=12, hdop=0.8,
        heartbeat_age_s=0.3, link_loss_percent=0.0,
    )
    return replace(base, **changes)


def test_online_plan_on_the_ground_says_return_would_do_nothing() -> None:
    """px4-reference.md §2/§8: landed, PX4 accepts Return and does nothing; plan says so."""
    from rtlctl.base.snapshot import LandedState
    from rtlctl.core.planning import ON_GROUND_NOTE, report_from_snapshot

    facts = VehicleFacts("PX4", version_for_release(1, 16, 0), Airframe.MC)
    flying = report_from_snapshot(_snapshot(), facts, {})
    assert ON_GROUND_NOTE not in flying.notes
    assert flying.plan.return_alt_m == pytest.approx(60.0)  # px4-1.16 default RTL_RETURN_ALT
    landed = report_from_snapshot(
        _snapshot(armed=False, in_air=False, landed_state=LandedState.ON_GROUND), facts, {}
    )
    assert landed.notes[0] == ON_GROUND_NOTE
    assert any("--from N,E,UP" in line for line in render(landed))
    assert report_to_dict(landed)["notes"][0] == ON_GROUND_NOTE
