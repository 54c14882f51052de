"""The fallback's pure parts: setpoints from plan + phase + position, safety decisions, setup.

The full matrix of cone angles, starts inside/outside RTL_MIN_DIST and above/below RTL_RETURN_ALT
is covered here (cheap); the flight tests fly a few of its cells for real.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Unpack

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.errors import ModeChangedError, PilotTookOverError, RefusedError
from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, Snapshot, VtolState
from rtlctl.core.planning import SEED_FOR_FALLBACK, Start, VehicleFacts, build_report, choose_rule
from rtlctl.core.returnlogic import (
    CONE_ANGLES_DEG,
    PX4_RULES,
    Airframe,
    Phase,
    ReturnParams,
    Rule,
    haversine_m,
    ned_from,
    offset_deg,
    plan_return,
    version_for_release,
)
from rtlctl.fallback.safety import (
    LinkLossAction,
    battery_critical,
    link_loss_warnings,
    mode_verdict,
    refusal,
    sticks_moved,
    sticks_take_over,
)
from rtlctl.fallback.setpoints import Track
from rtlctl.fallback.setup import params_source
from tests.snapshot_fields import SnapshotChanges

HOME = GeoPoint(47.397742, 8.545594, 488.0)
PARAMS = ReturnParams(
    return_alt_m=30, descend_alt_m=10, land_delay_s=0, min_dist_m=10, cone_angle_deg=45,
    acc_rad_m=2, loiter_radius_m=80,
)


def at(n: float, e: float, up: float) -> GeoPoint:
    lat, lon = offset_deg(HOME.lat_deg, HOME.lon_deg, n, e)
    return GeoPoint(lat, lon, HOME.alt_amsl_m + up)


def track_for(n: float, e: float, up: float, params: ReturnParams = PARAMS,
              rule: Rule = Rule.SEED, airframe: Airframe = Airframe.MC) -> Track:
    start = at(n, e, up)
    d = haversine_m(start.lat_deg, start.lon_deg, HOME.lat_deg, HOME.lon_deg)
    plan = plan_return(distance_m=d, altitude_m=up, params=params, rule=rule, airframe=airframe,
                       in_fixed_wing=airframe is Airframe.FW)
    return Track.build(plan, HOME, start, cruise_m_s=5.0)


def local(sp_lat: float, sp_lon: float) -> tuple[float, float]:
    return ned_from(HOME.lat_deg, HOME.lon_deg, sp_lat, sp_lon)


# -- setpoints ------------------------------------------------------------------------------


@pytest.mark.parametrize("cone", CONE_ANGLES_DEG)
@pytest.mark.parametrize("start", [(6, 4, 3), (60, 40, 15), (120, -80, 45), (-30, 200, 20)])
@pytest.mark.parametrize("rule", PX4_RULES)
def test_every_phase_flies_the_plans_altitude(cone: int, start: tuple[float, float, float],
                                              rule: Rule) -> None:
    """The matrix: cone angles × inside/outside RTL_MIN_DIST × above/below RTL_RETURN_ALT."""
    params = ReturnParams(**{**PARAMS.__dict__, "cone_angle_deg": cone})
    track = track_for(*start, params=params, rule=rule)
    plan = track.plan
    pos = at(*start)
    for step in plan.steps:
        sp = track.setpoint(step.phase, pos)
        if step.phase in (Phase.LAND, Phase.LANDED):
            continue
        assert sp.alt_amsl_m - HOME.alt_amsl_m == pytest.approx(step.target_alt_m, abs=1e-6)
    cruise = track.setpoint(Phase.RETURN, pos)
    assert cruise.alt_amsl_m - HOME.alt_amsl_m == pytest.approx(plan.return_alt_m, abs=1e-6)


def test_multicopter_climbs_over_the_start_point() -> None:
    track = track_for(60, 40, 5)
    sp = track.setpoint(Phase.CLIMB, at(60, 40, 5))
    n, e = local(sp.lat_deg, sp.lon_deg)
    assert (n, e) == pytest.approx((60, 40), abs=0.01)
    assert sp.alt_amsl_m == pytest.approx(HOME.alt_amsl_m + track.plan.return_alt_m)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-400, 400), st.floats(-400, 400),  # start
    st.floats(0, 1), st.floats(-15, 15),  # where along the line, how far off it
)
def test_return_carrot_is_on_the_line_ahead_and_never_past_home(
    sn: float, se: float, frac: float, off: float
) -> None:
    if math.hypot(sn, se) < 5:
        return
    track = track_for(sn, se, 40)
    length = track.length_m
    # a vehicle somewhere near the line
    pn = sn + track.dir_n * frac * length - track.dir_e * off
    pe = se + track.dir_e * frac * length + track.dir_n * off
    sp = track.setpoint(Phase.RETURN, at(pn, pe, 40))
    cn, ce = local(sp.lat_deg, sp.lon_deg)
    assert abs(track.cross_track_m(cn, ce)) < 0.05  # on the start→home line
    s_vehicle = track.along_track_m(pn, pe)
    s_carrot = track.along_track_m(cn, ce)
    assert s_carrot >= s_vehicle - 0.05  # ahead of the vehicle
    assert s_carrot <= length + 0.05  # never beyond home
    if s_vehicle + track.lead_m < length:
        assert s_carrot - s_vehicle == pytest.approx(track.lead_m, abs=0.05)


def test_fixed_wing_aims_at_home_and_circles_it() -> None:
    track = track_for(400, 0, 50, params=ReturnParams(**{**PARAMS.__dict__, "land_delay_s": -1}),
                      airframe=Airframe.FW)
    for phase in (Phase.CLIMB, Phase.RETURN, Phase.DESCEND, Phase.CIRCLING):
        sp = track.setpoint(phase, at(300, 10, 60))
        assert local(sp.lat_deg, sp.lon_deg) == pytest.approx((0, 0), abs=1e-6)
    assert track.plan.phases[-1] is Phase.CIRCLING


def test_offboard_landing_descends_at_landing_speed_to_below_home() -> None:
    track = track_for(0.5, 0.5, 10)
    sp = track.land_setpoint(at(0, 0, 10))
    assert sp.alt_amsl_m - HOME.alt_amsl_m == pytest.approx(10 - track.land_speed_m_s)
    low = track.land_setpoint(at(0, 0, 0.2))
    assert low.alt_amsl_m < HOME.alt_amsl_m


# -- safety ---------------------------------------------------------------------------------


def snap(**kw: Unpack[SnapshotChanges]) -> Snapshot:
    base = Snapshot(
        time_s=0.0, connected=True, position=at(50, 0, 20), alt_rel_m=20.0, home=HOME,
        velocity_ned_m_s=(0.0, 0.0, 0.0), flight_mode=FlightMode.HOLD, armed=True, in_air=True,
        landed_state=LandedState.IN_AIR, vtol_state=VtolState.UNDEFINED, battery_percent=80.0,
        battery_voltage_v=16.0, gps_fix_type=3, satellites=12, hdop=0.8, heartbeat_age_s=0.2,
        link_loss_percent=0.0,
    )
    return replace(base, **kw)


@pytest.mark.parametrize(
    ("kw", "word"),
    [
        ({"in_air": False, "landed_state": LandedState.ON_GROUND}, "on the ground"),
        ({"armed": False}, "on the ground"),
        ({"position": None}, "global position"),
        ({"gps_fix_type": 2}, "global position"),
        ({"home": None}, "home"),
        ({"connected": False}, "not connected"),
    ],
)
def test_refuses_to_start(kw: SnapshotChanges, word: str) -> None:
    err = refusal(snap(**kw))
    assert isinstance(err, RefusedError) and err.exit_code == 4
    assert word in err.message and ";" in err.message  # problem; fix


def test_starts_in_the_air_with_gps_and_home() -> None:
    assert refusal(snap()) is None


def test_mode_change_verdicts() -> None:
    allowed = frozenset({FlightMode.OFFBOARD})
    assert mode_verdict(FlightMode.OFFBOARD, allowed) is None
    assert mode_verdict(FlightMode.UNKNOWN, allowed) is None
    for pilot in (FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL):
        stop = mode_verdict(pilot, allowed)
        assert stop is not None and isinstance(stop.error, PilotTookOverError)
        assert stop.error.exit_code == 5 and "pilot has control" in stop.message
    for other in (FlightMode.HOLD, FlightMode.LAND, FlightMode.RETURN):
        stop = mode_verdict(other, allowed)
        assert stop is not None and isinstance(stop.error, ModeChangedError)
        assert stop.error.exit_code == 6


def test_sticks() -> None:
    assert sticks_take_over(1, critical_battery=False)  # bit0: sticks take over a return
    assert sticks_take_over(2, critical_battery=False)
    assert not sticks_take_over(0, critical_battery=False)
    assert not sticks_take_over(3, critical_battery=True)  # PX4 ignores them then
    assert sticks_moved((0, 0, 0, 0), (0.8, -0.7, 0, 0))
    assert not sticks_moved((0.5, 0, 0, 0), (0.6, 0, 0, 0))


def test_battery_critical() -> None:
    assert battery_critical(6.0, 0.07)
    assert not battery_critical(8.0, 0.07)
    assert not battery_critical(None, 0.07)
    assert battery_critical(5.0, None)


@pytest.mark.parametrize(("action", "loud"), [(0, False), (4, False), (5, False), (6, True),
                                               (7, True)])
def test_link_loss_warnings(action: int, loud: bool) -> None:
    lines = link_loss_warnings(LinkLossAction(1.0, action), 1)
    assert lines[0].startswith("DANGER") is loud
    assert "1 s (COM_OF_LOSS_T)" in lines[0] and f"COM_OBL_RC_ACT {action}" in lines[0]
    if action == 7:
        assert "DISARMS" in lines[0]
    if action == 6:
        assert "TERMINATES" in lines[0]


# -- setup ----------------------------------------------------------------------------------


def facts(autopilot: str = "PX4", version: int = 0) -> VehicleFacts:
    return VehicleFacts(autopilot, version, Airframe.MC)


def fallback_rule(f: VehicleFacts | None, override: Rule | None) -> Rule:
    """The rule the fallback flies, as `return` gets it: build_report's fallback plan."""
    report = build_report(
        start=Start(100.0, 20.0), facts=f, airframe=Airframe.MC, in_fixed_wing=False,
        vehicle_params={}, profile_params=None, rule_override=override,
    )
    assert report.fallback_rule_choice.rule is report.fallback_plan.rule
    return report.fallback_plan.rule


def test_the_fallback_flies_the_release_rule_else_the_seed_page() -> None:
    assert fallback_rule(None, None) is Rule.SEED
    assert fallback_rule(facts(version=0), None) is Rule.SEED
    assert fallback_rule(facts(version=version_for_release(1, 16)), None) is Rule.PX4_1_16
    assert fallback_rule(facts(version=version_for_release(1, 14)), None) is Rule.PX4_1_15
    assert fallback_rule(facts(version=version_for_release(1, 16)), Rule.SEED) is Rule.SEED
    # issue 12: an ArduCopter 4.x flies (and falls back to) its own rule
    assert fallback_rule(facts("ArduPilot", version_for_release(4, 5)), None) is Rule.ARDUCOPTER_4_6


def test_plan_and_fallback_choose_the_rule_in_one_place() -> None:
    """Only the words for the seed page differ between `plan` and the fallback."""
    for f in (None, facts(version=version_for_release(1, 13)), facts("ArduPilot", 1)):
        for override in (None, Rule.PX4_1_11):
            a, b = choose_rule(f, override), choose_rule(f, override, SEED_FOR_FALLBACK)
            assert a.rule is b.rule
    assert choose_rule(None, None, SEED_FOR_FALLBACK).source == SEED_FOR_FALLBACK


def test_params_source_says_where_the_numbers_came_from() -> None:
    full = {"RTL_RETURN_ALT": 45.0, "RTL_DESCEND_ALT": 12.0, "RTL_LAND_DELAY": 1.0,
            "RTL_MIN_DIST": 5.0, "RTL_CONE_ANG": 25, "NAV_ACC_RAD": 2.0}
    assert params_source(full, Rule.SEED) == "vehicle parameters"
    src = params_source({"RTL_RETURN_ALT": 45.0}, Rule.PX4_1_16)
    assert src.startswith("vehicle parameters") and "RTL_DESCEND_ALT" in src
    src = params_source({"MPC_XY_CRUISE": 5.0}, Rule.SEED)
    assert "defaults" in src and "no Return parameters" in src
