"""The return-altitude rules against PX4's own numbers (tests/data/return_altitude.csv), plus
properties."""

from __future__ import annotations

import csv
import math
from typing import NotRequired, TypedDict

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtlctl.core.returnlogic import (
    CONE_ANGLES_DEG,
    PX4_RULES,
    Airframe,
    Ending,
    Phase,
    Progress,
    ReturnParams,
    Rule,
    first_phase,
    haversine_m,
    ned_from,
    next_phase,
    offset_deg,
    parse_release,
    plan_return,
    return_altitude,
    rule_for_version,
    version_for_release,
)
from tests.datafiles import vectors_file

VECTORS = vectors_file()

COLUMNS = {
    "seed_page": Rule.SEED,
    "px4_1_11": Rule.PX4_1_11,
    "px4_1_13": Rule.PX4_1_13,
    "px4_1_15": Rule.PX4_1_15,
    "px4_1_16": Rule.PX4_1_16,
}


def _rows() -> list[dict[str, str]]:
    with VECTORS.open() as f:
        return list(csv.DictReader(f))


def _params(row: dict[str, str]) -> ReturnParams:
    return ReturnParams(
        return_alt_m=float(row["RTL_RETURN_ALT"]),
        descend_alt_m=float(row["RTL_DESCEND_ALT"]),
        min_dist_m=float(row["RTL_MIN_DIST"]),
        acc_rad_m=float(row["NAV_ACC_RAD"]),
        cone_angle_deg=int(float(row["RTL_CONE_ANG"])),
    )


def test_every_vector_row_matches_px4() -> None:
    rows = _rows()
    assert len(rows) == 400
    mismatches = []
    for i, row in enumerate(rows):
        params = _params(row)
        d, h = float(row["distance_m"]), float(row["altitude_m"])
        for column, rule in COLUMNS.items():
            got = return_altitude(d, h, params, rule).altitude_m
            want = float(row[column])
            if not math.isclose(got, want, abs_tol=1e-3):
                mismatches.append((i, column, d, h, got, want))
    assert mismatches == []


# The worked cases of px4-reference.md §1 (independent of the CSV).
WORKED = [
    # d, h, overrides, (≤1.11, 1.12–1.15, 1.16+)
    (50, 5, {}, (50, 60, 60)),
    (8, 3, {}, (30, 8, 8)),
    (8, 3, {"cone_angle_deg": 25}, (30, 17.16, 17.16)),
    (1, 0.5, {}, (30, 2, 2)),
    (300, 80, {}, (80, 80, 80)),
    (8, 3, {"cone_angle_deg": 0}, (30, 60, 60)),
    (20, 3, {"return_alt_m": 10, "acc_rad_m": 10, "min_dist_m": 100}, (30, 20, 10)),
]


@pytest.mark.parametrize(("d", "h", "overrides", "want"), WORKED)
def test_worked_cases(
    d: float, h: float, overrides: dict[str, float], want: tuple[float, ...]
) -> None:
    base = ReturnParams(
        return_alt_m=60, descend_alt_m=30, acc_rad_m=2, min_dist_m=10, cone_angle_deg=45
    )
    params = ReturnParams(**{**base.__dict__, **overrides})
    got = [
        return_altitude(d, h, params, r).altitude_m
        for r in (Rule.PX4_1_11, Rule.PX4_1_13, Rule.PX4_1_16)
    ]
    assert got == pytest.approx(list(want), abs=0.01)
    assert return_altitude(d, h, params, Rule.PX4_1_15).altitude_m == pytest.approx(
        want[1], abs=0.01
    )


positive = st.floats(min_value=0.0, max_value=2000.0, allow_nan=False)
params_st = st.builds(
    ReturnParams,
    return_alt_m=st.floats(min_value=0, max_value=300),
    descend_alt_m=st.floats(min_value=0, max_value=150),
    land_delay_s=st.sampled_from([-1.0, 0.0, 0.5, 5.0]),
    min_dist_m=st.floats(min_value=0.5, max_value=500),
    cone_angle_deg=st.sampled_from(CONE_ANGLES_DEG),
    acc_rad_m=st.floats(min_value=0.05, max_value=200),
    loiter_radius_m=st.floats(min_value=25, max_value=1000),
)


@given(d=positive, h=positive, params=params_st, rule=st.sampled_from(PX4_RULES))
def test_never_below_current_altitude_except_v111_inside_min_dist(
    d: float, h: float, params: ReturnParams, rule: Rule
) -> None:
    alt = return_altitude(d, h, params, rule).altitude_m
    if rule is Rule.PX4_1_11 and d <= params.min_dist_m:
        assert alt == params.descend_alt_m  # v1.11's code may descend here; the page may not
    elif rule is Rule.PX4_1_16 and h > params.return_alt_m:
        # PX4's constrain(r, h, RET) returns RET when the bounds cross and r >= h (the vectors
        # confirm it): v1.16 may descend to RTL_RETURN_ALT when 2·NAV_ACC_RAD is above both.
        assert alt >= h - 1e-9 or alt == params.return_alt_m
    else:
        assert alt >= h - 1e-9


@given(d=positive, h=positive, params=params_st, rule=st.sampled_from([Rule.SEED, Rule.PX4_1_11]))
def test_old_rules_never_below_descend_alt(
    d: float, h: float, params: ReturnParams, rule: Rule
) -> None:
    assert return_altitude(d, h, params, rule).altitude_m >= params.descend_alt_m - 1e-9


@given(d=positive, h=positive, params=params_st)
def test_v116_never_above_max_of_current_and_return_alt(
    d: float, h: float, params: ReturnParams
) -> None:
    alt = return_altitude(d, h, params, Rule.PX4_1_16).altitude_m
    assert alt <= max(h, params.return_alt_m) + 1e-9


@given(d=positive, h=positive, params=params_st, rule=st.sampled_from(PX4_RULES))
def test_fixed_wing_is_max_of_current_and_return_alt(
    d: float, h: float, params: ReturnParams, rule: Rule
) -> None:
    alt = return_altitude(d, h, params, rule, fixed_wing=True).altitude_m
    assert alt == max(h, params.return_alt_m)


@given(
    h=positive,
    params=params_st,
    rule=st.sampled_from([Rule.PX4_1_15, Rule.PX4_1_16]),
)
def test_no_cone_is_return_alt_or_higher(h: float, params: ReturnParams, rule: Rule) -> None:
    p = ReturnParams(**{**params.__dict__, "cone_angle_deg": 0})
    assert return_altitude(300.0, h, p, rule).altitude_m == max(h, p.return_alt_m)


def test_rule_for_version() -> None:
    assert rule_for_version(0x011000FF) is Rule.PX4_1_16
    assert rule_for_version(version_for_release(1, 15, 4)) is Rule.PX4_1_15
    assert rule_for_version(version_for_release(1, 14, 0)) is Rule.PX4_1_15
    assert rule_for_version(version_for_release(1, 13, 3)) is Rule.PX4_1_13
    assert rule_for_version(version_for_release(1, 12, 0)) is Rule.PX4_1_13
    assert rule_for_version(version_for_release(1, 11, 3)) is Rule.PX4_1_11
    assert rule_for_version(version_for_release(1, 10, 0)) is Rule.PX4_1_11
    assert rule_for_version(version_for_release(1, 17, 0)) is Rule.PX4_1_16
    assert rule_for_version(0) is None
    assert parse_release("v1.16.0") == (1, 16)
    with pytest.raises(ValueError):
        parse_release("sixteen")


@given(
    lat=st.floats(min_value=-70, max_value=70),
    lon=st.floats(min_value=-179, max_value=179),
    n=st.floats(min_value=-3000, max_value=3000),
    e=st.floats(min_value=-3000, max_value=3000),
)
def test_offset_and_distance_agree(lat: float, lon: float, n: float, e: float) -> None:
    lat2, lon2 = offset_deg(lat, lon, n, e)
    assert haversine_m(lat, lon, lat2, lon2) == pytest.approx(math.hypot(n, e), rel=2e-3, abs=0.05)
    n2, e2 = ned_from(lat, lon, lat2, lon2)
    assert (n2, e2) == pytest.approx((n, e), abs=1e-6)


# --------------------------------------------------------------------------- plans and phases

QUAD = ReturnParams(
    return_alt_m=45,
    descend_alt_m=10,
    land_delay_s=0,
    min_dist_m=10,
    cone_angle_deg=45,
    acc_rad_m=2,
    loiter_radius_m=80,
)


def test_quad_v116_land_delay_zero_goes_straight_to_land() -> None:
    plan = plan_return(distance_m=150, altitude_m=19.5, params=QUAD, rule=Rule.PX4_1_16)
    assert plan.phases == (Phase.CLIMB, Phase.RETURN, Phase.LAND, Phase.LANDED)
    assert plan.return_alt_m == 45
    assert plan.ending is Ending.LAND


def test_quad_v115_stops_at_descend_alt_first() -> None:
    plan = plan_return(distance_m=150, altitude_m=19.5, params=QUAD, rule=Rule.PX4_1_15)
    assert plan.phases == (
        Phase.CLIMB,
        Phase.RETURN,
        Phase.DESCEND,
        Phase.HOLD,
        Phase.LAND,
        Phase.LANDED,
    )
    assert plan.hold_alt_m == 10


def test_seed_always_descends_holds_lands() -> None:
    plan = plan_return(distance_m=150, altitude_m=60, params=QUAD, rule=Rule.SEED)
    assert plan.phases == (Phase.RETURN, Phase.DESCEND, Phase.HOLD, Phase.LAND, Phase.LANDED)


def test_land_delay_minus_one_holds_forever() -> None:
    params = ReturnParams(**{**QUAD.__dict__, "land_delay_s": -1.0})
    plan = plan_return(distance_m=150, altitude_m=19.5, params=params, rule=Rule.PX4_1_16)
    assert plan.phases[-1] is Phase.HOLD
    assert plan.ending is Ending.HOLD
    assert math.isinf(plan.steps[-1].duration_s)
    assert math.isfinite(plan.time_estimate_s)


def test_plane_circles_forever_at_min_of_descend_and_return_alt() -> None:
    params = ReturnParams(
        return_alt_m=45, descend_alt_m=100, land_delay_s=-1, acc_rad_m=10, loiter_radius_m=80
    )
    plan = plan_return(
        distance_m=400, altitude_m=40, params=params, rule=Rule.PX4_1_16, airframe=Airframe.FW
    )
    assert plan.fixed_wing_return
    assert plan.phases == (Phase.RETURN, Phase.DESCEND, Phase.CIRCLING)
    assert plan.hold_alt_m == 45
    assert plan.ending is Ending.CIRCLE
    assert plan.arrival_radius_m == 90


def test_vtol_in_fw_transitions_before_landing() -> None:
    params = ReturnParams(return_alt_m=45, descend_alt_m=30, land_delay_s=0, acc_rad_m=10)
    plan = plan_return(
        distance_m=480,
        altitude_m=29,
        params=params,
        rule=Rule.PX4_1_16,
        airframe=Airframe.VTOL,
        in_fixed_wing=True,
    )
    assert plan.phases == (
        Phase.CLIMB,
        Phase.RETURN,
        Phase.DESCEND,
        Phase.TRANSITION,
        Phase.LAND,
        Phase.LANDED,
    )
    mc = plan_return(
        distance_m=480, altitude_m=29, params=params, rule=Rule.PX4_1_16, airframe=Airframe.VTOL
    )
    assert Phase.TRANSITION not in mc.phases


class PlanArgs(TypedDict):
    """plan_return's arguments, to make the same plan twice."""

    distance_m: float
    altitude_m: float
    params: ReturnParams
    rule: Rule
    airframe: NotRequired[Airframe]
    in_fixed_wing: NotRequired[bool | None]


def _fly(plan_kwargs: PlanArgs) -> list[Phase]:
    """Drive the phase machine with an idealised vehicle that reaches each target at once."""
    plan = plan_return(**plan_kwargs)
    phase = first_phase(plan, plan.start_alt_m, landed=False)
    seen = [phase]
    alt, dist, in_fw = plan.start_alt_m, plan.distance_m, plan.fixed_wing_return
    for _ in range(50):
        step = plan.target_for(phase)
        if step is not None:
            alt = step.target_alt_m
            if step.over_home and phase is not Phase.CLIMB:
                dist = 0.0
        if phase is Phase.TRANSITION:
            in_fw = False
        landed = phase is Phase.LAND
        nxt = next_phase(plan, phase, Progress(dist, alt, 1e9, landed, in_fw))
        if nxt is phase:
            break
        phase = nxt
        seen.append(phase)
    return seen


@pytest.mark.parametrize("rule", PX4_RULES)
@pytest.mark.parametrize("airframe", list(Airframe))
@pytest.mark.parametrize("land_delay_s", [-1.0, 0.0, 3.0])
def test_phase_machine_walks_the_plan(rule: Rule, airframe: Airframe, land_delay_s: float) -> None:
    params = ReturnParams(return_alt_m=50, descend_alt_m=20, land_delay_s=land_delay_s, acc_rad_m=5)
    kwargs = PlanArgs(
        distance_m=300.0,
        altitude_m=10.0,
        params=params,
        rule=rule,
        airframe=airframe,
        in_fixed_wing=airframe is Airframe.VTOL,
    )
    plan = plan_return(**kwargs)
    assert tuple(_fly(kwargs)) == plan.phases


def test_landed_return_does_nothing() -> None:
    plan = plan_return(distance_m=0, altitude_m=0, params=QUAD, rule=Rule.PX4_1_16)
    assert first_phase(plan, 0.0, landed=True) is Phase.IDLE
    assert next_phase(plan, Phase.IDLE, Progress(0, 0, 10, True)) is Phase.IDLE


def test_from_px4_prefers_rtl_loiter_rad() -> None:
    p = ReturnParams.from_px4(
        {"RTL_RETURN_ALT": 30, "RTL_CONE_ANG": 45.0, "NAV_LOITER_RAD": -50, "RTL_LOITER_RAD": 70}
    )
    assert (p.return_alt_m, p.cone_angle_deg, p.loiter_radius_m) == (30, 45, 70)
    assert ReturnParams.from_px4({"NAV_LOITER_RAD": -50}).loiter_radius_m == 50
