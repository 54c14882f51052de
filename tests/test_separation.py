"""The separation schedule: flown return and hold altitudes stacked, checked with returnlogic."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.core.returnlogic import (
    CONE_ANGLES_DEG,
    PX4_RULES,
    Airframe,
    ReturnParams,
    Rule,
    plan_return,
    return_altitude,
)
from rtlctl.core.separation import Returner, Schedule, own_return_alt_m, stack

QUAD = ReturnParams(
    return_alt_m=30, descend_alt_m=10, land_delay_s=0, min_dist_m=10, cone_angle_deg=45,
    acc_rad_m=2,
)


def quad(sysid: int, d: float, h: float, rule: Rule = Rule.PX4_1_16) -> Returner:
    return Returner(sysid, d, h, QUAD, (rule,), release=(1, 16))  # QUAD is frozen: shared


def _flown(v: Returner, params: ReturnParams) -> list[float]:
    return [
        return_altitude(v.distance_m, v.altitude_m, params, r,
                        fixed_wing=v.fixed_wing_return).altitude_m
        for r in v.rules
    ]


def _holds(v: Returner, params: ReturnParams) -> list[float]:
    return [
        plan_return(distance_m=v.distance_m, altitude_m=v.altitude_m, params=params, rule=r,
                    airframe=v.airframe, in_fixed_wing=v.fixed_wing_return).hold_alt_m
        for r in v.rules
    ]


def check_schedule(vehicles: list[Returner], sched: Schedule, sep: float) -> None:
    """What every schedule must hold, recomputed from returnlogic and the slots' parameters."""
    by_id = {v.sysid: v for v in vehicles}
    assert sorted(s.sysid for s in sched.slots) == sorted(by_id)
    assert [s.land_order for s in sched.slots] == list(range(1, len(vehicles) + 1))
    flown, holds = [], []
    for s in sched.slots:
        v = by_id[s.sysid]
        f = _flown(v, s.params)
        h = _holds(v, s.params)
        assert abs(max(f) - s.return_alt_m) < 1e-3 and abs(max(h) - s.hold_alt_m) < 1e-3
        if sched.ok:
            assert max(f) - min(f) < 1e-3  # every rule the vehicle may fly by agrees
        assert s.params.land_delay_s == -1
        assert s.return_alt_m >= own_return_alt_m(v) - 1e-3  # never lower than its own choice
        assert s.hold_alt_m <= s.return_alt_m + 1e-3
        flown.append(s.return_alt_m)
        holds.append(s.hold_alt_m)
        # the uploaded changes are exactly the differences
        for name, value in s.changes:
            assert getattr(s.params, ReturnParams.PX4_NAMES[name]) == value
    if sched.problems:
        return
    assert flown == sorted(flown)  # landing order is lowest first
    for i in range(len(flown)):
        for j in range(i):
            assert abs(flown[i] - flown[j]) >= sep - 1e-3
            assert abs(holds[i] - holds[j]) >= sep - 1e-3
        if i:
            # a vehicle holds above the return level of every vehicle below it
            assert holds[i] >= flown[i - 1] + sep - 1e-3


def test_ten_quads_with_one_return_altitude_get_ten_levels() -> None:
    vehicles = [quad(i, 50 + 20 * i, 20) for i in range(1, 11)]
    sched = stack(vehicles, 5)
    assert sched.ok, sched.problems
    assert [s.return_alt_m for s in sched.slots] == [30 + 5 * k for k in range(10)]
    assert sched.slots[0].hold_alt_m == 10  # the lowest keeps the crew's descend altitude
    assert [s.hold_alt_m for s in sched.slots[1:]] == [35 + 5 * k for k in range(9)]
    first = sched.slots[0]
    assert dict(first.changes) == {"RTL_LAND_DELAY": -1.0}  # it already flies at 30 m
    check_schedule(vehicles, sched, 5)


def test_a_vehicle_already_high_gets_the_top_and_nobody_goes_below_their_own() -> None:
    vehicles = [quad(1, 100, 80), quad(2, 100, 10), quad(3, 120, 12)]
    sched = stack(vehicles, 5)
    assert [s.sysid for s in sched.slots] == [2, 3, 1]
    assert sched.slot(1).return_alt_m == 80  # v1.16 flies a higher vehicle at its altitude
    check_schedule(vehicles, sched, 5)


def test_inside_min_dist_the_cone_is_switched_off_to_reach_the_level() -> None:
    # 6 m from home: v1.16's cone would return at max(h, 2·ACC) = 5 m whatever RTL_RETURN_ALT
    vehicles = [quad(1, 60, 5), quad(2, 6, 5), quad(3, 6.5, 5)]
    sched = stack(vehicles, 5)
    assert sched.ok, sched.problems
    assert sched.slot(2).return_alt_m == 6 and sched.slot(2).params.cone_angle_deg != 0
    near = sched.slot(3)
    assert near.params.cone_angle_deg == 0 and ("RTL_CONE_ANG", 0.0) in near.changes
    check_schedule(vehicles, sched, 5)


def test_seed_rule_inside_min_dist_holds_at_its_level() -> None:
    vehicles = [quad(1, 60, 5, Rule.SEED), quad(2, 6, 5, Rule.PX4_1_11)]
    sched = stack(vehicles, 8)
    check_schedule(vehicles, sched, 8)
    assert sched.ok, sched.problems


def test_a_vehicle_no_parameter_can_move_is_pinned_and_a_clash_is_reported() -> None:
    # v1.13 within NAV_ACC_RAD flies max(2·d, h) whatever RTL_RETURN_ALT or the cone say
    a = quad(1, 1, 30, Rule.PX4_1_13)
    b = quad(2, 1.5, 31, Rule.PX4_1_13)
    sched = stack([a, b], 5)
    assert not sched.ok and "whatever its parameters" in sched.problems[0]
    check_schedule([a, b], sched, 5)
    # with a free vehicle the pinned one keeps its altitude and the other fits around it
    c = quad(3, 200, 20, Rule.PX4_1_13)
    sched = stack([a, c], 5)
    assert sched.ok and sched.slot(1).return_alt_m == 30
    assert sched.slot(3).return_alt_m == 35
    check_schedule([a, c], sched, 5)


def test_old_release_maximum_is_reported() -> None:
    vehicles = [replace(quad(i, 100, 10, Rule.PX4_1_13), release=(1, 13)) for i in range(1, 32)]
    sched = stack(vehicles, 5)
    assert any("maximum 150" in p for p in sched.problems)


def test_fallback_rule_too() -> None:
    # autopilot's rule and the seed page's (the fallback's) must both fly the level
    v = Returner(1, 25, 10, QUAD, (Rule.PX4_1_16, Rule.SEED), release=(1, 16))
    w = Returner(2, 300, 10, QUAD, (Rule.PX4_1_16, Rule.SEED), release=(1, 16))
    sched = stack([v, w], 5)
    assert sched.ok, sched.problems
    check_schedule([v, w], sched, 5)


def test_a_vehicle_that_is_not_a_px4_is_named_and_left_out() -> None:
    ardu = Returner(2, 100, 10, QUAD, (Rule.ARDUCOPTER_4_6,))
    sched = stack([quad(1, 100, 10), ardu], 5)
    assert [s.sysid for s in sched.slots] == [1]
    assert "vehicle 2 is not a PX4" in sched.problems[0]


def test_separation_must_be_positive() -> None:
    with pytest.raises(ValueError):
        stack([quad(1, 10, 10)], 0)


# --------------------------------------------------------------------------- properties

_rules = st.sampled_from(list(PX4_RULES))


@st.composite
def returners(draw: st.DrawFn) -> list[Returner]:
    n = draw(st.integers(1, 12))
    out = []
    for sysid in range(1, n + 1):
        airframe = draw(st.sampled_from([Airframe.MC, Airframe.MC, Airframe.FW, Airframe.VTOL]))
        fw = airframe is Airframe.FW or (airframe is Airframe.VTOL and draw(st.booleans()))
        rules = tuple(draw(st.lists(_rules, min_size=1, max_size=2, unique=True)))
        params = ReturnParams(
            return_alt_m=draw(st.sampled_from([10.0, 30.0, 45.0, 60.0, 100.0])),
            descend_alt_m=draw(st.sampled_from([2.0, 10.0, 30.0, 100.0])),
            land_delay_s=draw(st.sampled_from([-1.0, 0.0, 3.0])),
            min_dist_m=draw(st.sampled_from([0.5, 5.0, 10.0, 50.0])),
            cone_angle_deg=draw(st.sampled_from(CONE_ANGLES_DEG)),
            acc_rad_m=draw(st.sampled_from([0.5, 2.0, 10.0])),
        )
        out.append(
            Returner(
                sysid,
                distance_m=draw(st.floats(0, 400)),
                altitude_m=draw(st.floats(0.5, 120)),
                params=params,
                rules=rules,
                airframe=airframe,
                fixed_wing_return=fw,
                release=(1, 16),
            )
        )
    return out


@settings(max_examples=150, deadline=None)
@given(returners(), st.sampled_from([1.0, 3.0, 5.0, 12.5]))
def test_any_fleet_is_stacked_or_says_why(vehicles: list[Returner], sep: float) -> None:
    sched = stack(vehicles, sep)
    check_schedule(vehicles, sched, sep)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(15, 300), st.floats(2, 29)), min_size=1, max_size=20),
       _rules, st.sampled_from([2.0, 5.0, 10.0]))
def test_quads_outside_min_dist_always_stack(
    starts: list[tuple[float, float]], rule: Rule, sep: float
) -> None:
    vehicles = [quad(i, d, h, rule) for i, (d, h) in enumerate(starts, start=1)]
    sched = stack(vehicles, sep)
    assert sched.ok, sched.problems
    check_schedule(vehicles, sched, sep)
