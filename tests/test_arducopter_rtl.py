"""ArduCopter 4.6's return rule against ardupilot-reference.md's measured cases and mode_rtl.cpp.

The worked numbers are the SITL's (flown, not computed here); the properties are what
`ModeRTL::compute_return_target` guarantees whatever the parameters.
"""

from __future__ import annotations

import math
from typing import TypedDict

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtlctl.base.waypoints import Frame, RallyPoint
from rtlctl.core.arducopter_rtl import (
    RTL_ALT_MIN_M,
    ArduCopterParams,
    choose_destination,
    holding_at_end,
    landing_s,
    next_phase_of,
    plan_return,
    stopping_point,
    submode_name,
    target_altitude,
    travel_s,
)
from rtlctl.core.returnlogic import (
    PX4_RULES,
    AltitudeCase,
    Ending,
    Phase,
    Progress,
    ReturnParams,
    Rule,
    first_phase,
    offset_deg,
    return_altitude,
)

DEFAULTS = ArduCopterParams()


def _p(**changes: float) -> ArduCopterParams:
    return ArduCopterParams(**{**DEFAULTS.__dict__, **changes})


# -- the measured cases (ardupilot-reference.md) ---------------------------------------------


def test_cone_case_flown_on_the_sitl() -> None:
    """4 m out at 8 m, slope 3, RTL_CLIMB_MIN 1 m → 12.06 m predicted, 12.06 m flown."""
    decision = target_altitude(4.02, 8.0, _p(climb_min_m=1.0))
    assert decision.altitude_m == pytest.approx(12.06, abs=0.01)
    assert decision.case is AltitudeCase.AP_CONE
    assert decision.rule is Rule.ARDUCOPTER_4_6
    assert "ArduCopter 4.6" in decision.explanation


def test_rtl_alt_case_phases_and_time() -> None:
    """RTL_ALT 30 m, 150 m out at 15 m: climb, return at 10 m/s, loiter 5 s, descend 1.5 m/s
    then 0.5 m/s below 10 m, disarmed 72 s after the command."""
    plan = plan_return(distance_m=150, altitude_m=15, params=_p(return_alt_m=30))
    assert plan.return_alt_m == 30
    assert plan.return_altitude.case is AltitudeCase.AP_RTL_ALT
    assert plan.phases == (Phase.CLIMB, Phase.RETURN, Phase.HOLD, Phase.LAND, Phase.LANDED)
    climb, ret, hold, land, _ = plan.steps
    assert climb.duration_s == pytest.approx(9.0, abs=1.0)
    assert ret.duration_s == pytest.approx(150 / 10 + 10 / 2.5)
    assert hold.duration_s == 5.0 and hold.target_alt_m == 30
    assert land.duration_s == pytest.approx(20 / 1.5 + 10 / 0.5 + 1.0)
    assert plan.ending is Ending.LAND
    assert plan.time_estimate_s == pytest.approx(72, abs=8)


def test_final_alt_hovers_for_ever() -> None:
    plan = plan_return(distance_m=80, altitude_m=20, params=_p(final_alt_m=5.0))
    assert plan.phases == (Phase.RETURN, Phase.HOLD, Phase.DESCEND)
    assert plan.steps[-1].target_alt_m == 5.0
    assert plan.ending is Ending.HOLD and plan.hold_alt_m == 5.0
    assert holding_at_end(plan, Phase.DESCEND, 5.1)
    assert not holding_at_end(plan, Phase.DESCEND, 12.0)
    assert not holding_at_end(plan, Phase.HOLD, 20.0)


def test_altitude_fence_caps_the_return() -> None:
    values = {"FENCE_ENABLE": 1, "FENCE_TYPE": 7, "FENCE_ALT_MAX": 25, "FENCE_MARGIN": 2,
              "RTL_ALT": 4000}
    params = ArduCopterParams.from_ardupilot(values)
    decision = target_altitude(300, 10, params)
    assert (decision.altitude_m, decision.case) == (23.0, AltitudeCase.AP_FENCE)
    off = ArduCopterParams.from_ardupilot({**values, "FENCE_ENABLE": 0})
    assert target_altitude(300, 10, off).altitude_m == 40.0


# -- every branch ----------------------------------------------------------------------------

BRANCHES = [
    # d (from the stopping point), h, params, destination alt, want alt, want case
    (300, 10, {}, 0.0, 15.0, AltitudeCase.AP_RTL_ALT),
    (300, 40, {}, 0.0, 40.0, AltitudeCase.CURRENT_ALTITUDE),
    (300, 20, {"climb_min_m": 5}, 0.0, 25.0, AltitudeCase.AP_CLIMB_MIN),
    (2, 3, {"climb_min_m": 2}, 0.0, 6.0, AltitudeCase.AP_CONE),
    (1, 3, {"climb_min_m": 2}, 0.0, 5.0, AltitudeCase.AP_CLIMB_MIN),
    (1, 3, {}, 0.0, 3.0, AltitudeCase.CURRENT_ALTITUDE),
    (300, 10, {"return_alt_m": 0}, 0.0, 10.0, AltitudeCase.CURRENT_ALTITUDE),
    (3, 1, {"cone_slope": 0.4}, 0.0, 15.0, AltitudeCase.AP_RTL_ALT),  # < 0.5: no cone
    (3, 1, {"cone_slope": 0.5}, 0.0, 1.5, AltitudeCase.AP_CONE),
    (0, 0, {}, 0.0, RTL_ALT_MIN_M, AltitudeCase.AP_ALT_MIN),
    (300, 10, {}, 40.0, 40.0, AltitudeCase.AP_DESTINATION_ALT),
    (300, 10, {}, -20.0, 15.0, AltitudeCase.AP_RTL_ALT),  # negative rally altitudes ignored
    (300, 10, {"return_alt_m": -5}, 0.0, 10.0, AltitudeCase.CURRENT_ALTITUDE),
    (300, 10, {"cone_slope": -3}, 0.0, 15.0, AltitudeCase.AP_RTL_ALT),
]


@pytest.mark.parametrize(("d", "h", "changes", "dest", "want", "case"), BRANCHES)
def test_branches(
    d: float, h: float, changes: dict[str, float], dest: float, want: float, case: AltitudeCase
) -> None:
    decision = target_altitude(d, h, _p(**changes), destination_alt_m=dest)
    assert decision.altitude_m == pytest.approx(want)
    assert decision.case is case


def test_plan_uses_the_stopping_point_for_the_cone() -> None:
    """Moving toward home at 5 m/s, the stopping point is 5 m closer: the cone is lower."""
    n, e = stopping_point(20.0, 0.0, -5.0, 0.0, 2.5)
    assert (n, e) == pytest.approx((15.0, 0.0))
    plan = plan_return(distance_m=20, altitude_m=2, params=DEFAULTS, origin_distance_m=n)
    assert plan.return_alt_m == pytest.approx(15.0)  # 15 · 3 = 45 > RTL_ALT 15
    near = plan_return(distance_m=4, altitude_m=2, params=DEFAULTS, origin_distance_m=3)
    assert near.return_alt_m == pytest.approx(9.0)
    assert near.distance_m == 4


def test_negative_loiter_time_loiters_for_ever() -> None:
    plan = plan_return(distance_m=50, altitude_m=20, params=_p(loiter_time_s=-1.0))
    assert plan.phases == (Phase.RETURN, Phase.HOLD)
    assert math.isinf(plan.steps[-1].duration_s)
    assert plan.ending is Ending.HOLD and plan.params.land_delay_s == -1
    assert holding_at_end(plan, Phase.HOLD, 20.0)


def test_from_ardupilot_units_and_4_7_names() -> None:
    p = ArduCopterParams.from_ardupilot(
        {"RTL_ALT": 4000, "RTL_ALT_FINAL": 500, "RTL_CLIMB_MIN": 100, "RTL_LOIT_TIME": 2500,
         "RTL_SPEED": 800, "RTL_CONE_SLOPE": 2.0, "WPNAV_SPEED_UP": 300, "LAND_SPEED": 40}
    )
    assert (p.return_alt_m, p.final_alt_m, p.climb_min_m, p.loiter_time_s) == (40, 5, 1, 2.5)
    assert (p.speed_m_s, p.return_speed_m_s, p.cone_slope) == (8, 8, 2.0)
    assert (p.climb_speed_m_s, p.land_speed_m_s) == (3.0, 0.4)
    assert _p(speed_m_s=0).return_speed_m_s == DEFAULTS.wp_speed_m_s
    assert _p(land_speed_high_m_s=0).land_fast_m_s == DEFAULTS.descent_speed_m_s
    both = ArduCopterParams.from_ardupilot({"RTL_ALT": 1500, "RTL_ALT_M": 42.0})
    assert both.return_alt_m == 42.0
    assert ArduCopterParams.from_ardupilot({}, base=_p(return_alt_m=7)).return_alt_m == 7
    sp = p.speeds()
    assert (sp.climb_m_s, sp.cruise_m_s, sp.descent_m_s, sp.land_m_s) == (3.0, 8.0, 1.5, 0.4)


def test_landing_and_travel_times() -> None:
    assert landing_s(5, DEFAULTS) == pytest.approx(5 / 0.5 + 1.0)
    assert landing_s(30, _p(land_speed_high_m_s=3.0)) == pytest.approx(20 / 3 + 10 / 0.5 + 1)
    assert travel_s(0, 10, 2.5) == 0
    assert travel_s(4, 10, 1.0) == pytest.approx(4.0)  # never reaches 10 m/s
    assert travel_s(100, 10, 0) == pytest.approx(10.0)


def test_submode_names() -> None:
    assert submode_name(Phase.HOLD) == "LOITER_AT_HOME"
    assert submode_name(Phase.DESCEND) == "FINAL_DESCENT"


def test_px4_functions_refuse_the_arducopter_rule() -> None:
    assert Rule.ARDUCOPTER_4_6 not in PX4_RULES and not Rule.ARDUCOPTER_4_6.is_px4
    with pytest.raises(ValueError, match="arducopter_rtl"):
        return_altitude(10, 10, ReturnParams(), Rule.ARDUCOPTER_4_6)


# -- the destination (AP_Rally) ---------------------------------------------------------------

HOME = (47.397742, 8.545594, 488.0)


def _at(north_m: float, east_m: float = 0.0) -> tuple[float, float]:
    return offset_deg(HOME[0], HOME[1], north_m, east_m)


def _rally(north_m: float, alt_m: float = 20.0, frame: int = Frame.GLOBAL_RELATIVE_ALT
           ) -> RallyPoint:
    lat, lon = _at(north_m)
    return RallyPoint(lat, lon, alt_m, frame)


def test_destination_is_home_without_rally_points() -> None:
    dest = choose_destination(*_at(100), HOME)
    assert dest.rally_index is None and dest.alt_m == 0.0 and "no rally point" in dest.reason


def test_nearest_rally_point_within_the_limit() -> None:
    points = [_rally(400), _rally(150, 25)]
    dest = choose_destination(*_at(200), HOME, points)
    assert dest.rally_index == 1 and dest.alt_m == pytest.approx(25)
    assert "rally point 2" in dest.reason


def test_rally_points_beyond_the_limit_or_farther_than_home() -> None:
    far = choose_destination(*_at(1000), HOME, [_rally(1400)], limit_km=0.3)
    assert far.rally_index is None and "RALLY_LIMIT_KM" in far.reason
    unlimited = choose_destination(*_at(1000), HOME, [_rally(1400)], limit_km=0)
    assert unlimited.rally_index == 0
    closer_home = choose_destination(*_at(100), HOME, [_rally(250)])
    assert closer_home.rally_index is None and "closer" in closer_home.reason
    no_home = choose_destination(*_at(100), HOME, [_rally(250)], include_home=False)
    assert no_home.rally_index == 0


def test_amsl_rally_point_altitude_is_taken_above_home() -> None:
    dest = choose_destination(*_at(200), HOME, [_rally(180, 520.0, Frame.GLOBAL)])
    assert dest.alt_m == pytest.approx(32.0)
    plan = plan_return(distance_m=20, altitude_m=10, params=DEFAULTS, destination_alt_m=dest.alt_m)
    assert plan.return_altitude.case is AltitudeCase.AP_DESTINATION_ALT
    assert plan.return_alt_m == pytest.approx(32.0)


# -- the phase machine ------------------------------------------------------------------------


class PlanArgs(TypedDict):
    """plan_return's arguments, to make the same plan twice."""

    distance_m: float
    altitude_m: float
    params: ArduCopterParams


def _fly(plan_kwargs: PlanArgs) -> list[Phase]:
    """An idealised vehicle that reaches each phase's target at once."""
    plan = plan_return(**plan_kwargs)
    phase = first_phase(plan, plan.start_alt_m, landed=False)
    seen = [phase]
    alt, dist = plan.start_alt_m, plan.distance_m
    for _ in range(30):
        step = plan.target_for(phase)
        if step is not None:
            alt = step.target_alt_m
            if phase is not Phase.CLIMB:
                dist = 0.0
        nxt = next_phase_of(plan, phase, Progress(dist, alt, 1e9, phase is Phase.LAND))
        if nxt is phase:
            break
        phase = nxt
        seen.append(phase)
    return seen


@pytest.mark.parametrize("final_alt_m", [0.0, 5.0, 40.0])
@pytest.mark.parametrize("loiter_time_s", [0.0, 5.0, -1.0])
@pytest.mark.parametrize(("d", "h"), [(300, 5), (300, 50), (2, 1)])
def test_phase_machine_walks_the_plan(
    final_alt_m: float, loiter_time_s: float, d: float, h: float
) -> None:
    params = _p(final_alt_m=final_alt_m, loiter_time_s=loiter_time_s)
    kwargs = PlanArgs(distance_m=d, altitude_m=h, params=params)
    plan = plan_return(**kwargs)
    assert tuple(_fly(kwargs)) == plan.phases


def test_loiter_lasts_rtl_loit_time() -> None:
    plan = plan_return(distance_m=0, altitude_m=15, params=_p(loiter_time_s=5))
    hold = Progress(0.0, 15.0, 4.9, False)
    assert next_phase_of(plan, Phase.HOLD, hold) is Phase.HOLD
    done = Progress(0.0, 15.0, 5.0, False)
    assert next_phase_of(plan, Phase.HOLD, done) is Phase.LAND


# -- properties ------------------------------------------------------------------------------

dist = st.floats(min_value=0.0, max_value=3000.0, allow_nan=False)
alt = st.floats(min_value=0.0, max_value=500.0, allow_nan=False)
params_st = st.builds(
    ArduCopterParams,
    return_alt_m=st.floats(min_value=-10, max_value=300),
    final_alt_m=st.floats(min_value=-1, max_value=100),
    climb_min_m=st.floats(min_value=-5, max_value=50),
    cone_slope=st.floats(min_value=-3, max_value=10),
    loiter_time_s=st.sampled_from([-1.0, 0.0, 5.0]),
)


@given(d=dist, h=alt, params=params_st, dest=st.floats(min_value=-50, max_value=200))
def test_never_below_current_nor_above_the_highest_candidate(
    d: float, h: float, params: ArduCopterParams, dest: float
) -> None:
    got = target_altitude(d, h, params, destination_alt_m=dest).altitude_m
    assert got >= h
    highest = max(dest, params.return_alt_m, h + max(0.0, params.climb_min_m), RTL_ALT_MIN_M)
    assert got <= highest + 1e-9


@given(d=dist, h=alt, params=params_st)
def test_without_cone_it_is_the_highest_candidate(
    d: float, h: float, params: ArduCopterParams
) -> None:
    flat = ArduCopterParams(**{**params.__dict__, "cone_slope": 0.0})
    got = target_altitude(d, h, flat).altitude_m
    assert got == max(flat.return_alt_m, h + max(0.0, flat.climb_min_m), RTL_ALT_MIN_M)


@given(d1=dist, d2=dist, h=alt, params=params_st)
def test_farther_never_lower(d1: float, d2: float, h: float, params: ArduCopterParams) -> None:
    near, far = sorted((d1, d2))
    assert target_altitude(near, h, params).altitude_m <= target_altitude(far, h, params).altitude_m


@given(d=dist, h=alt, params=params_st)
def test_the_case_names_the_value(d: float, h: float, params: ArduCopterParams) -> None:
    decision = target_altitude(d, h, params)
    value = {
        AltitudeCase.AP_RTL_ALT: params.return_alt_m,
        AltitudeCase.AP_CLIMB_MIN: h + params.climb_min_m,
        AltitudeCase.AP_CONE: d * params.cone_slope,
        AltitudeCase.CURRENT_ALTITUDE: h,
        AltitudeCase.AP_ALT_MIN: RTL_ALT_MIN_M,
    }[decision.case]
    assert decision.altitude_m == pytest.approx(value)


@given(d=dist, h=alt, params=params_st)
def test_plan_is_consistent(d: float, h: float, params: ArduCopterParams) -> None:
    plan = plan_return(distance_m=d, altitude_m=h, params=params)
    assert plan.rule is Rule.ARDUCOPTER_4_6
    assert plan.phases[0] in (Phase.CLIMB, Phase.RETURN)
    assert Phase.HOLD in plan.phases
    assert all(s.duration_s >= 0 for s in plan.steps)
    assert (plan.ending is Ending.LAND) == (plan.phases[-1] is Phase.LANDED)
    assert tuple(_fly({"distance_m": d, "altitude_m": h, "params": params})) == plan.phases
