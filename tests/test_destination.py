"""The destination step (px4-reference.md §9), on cases worked by hand and on properties."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypedDict, Unpack

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.waypoints import Frame, MavCmd, Mission, MissionItem, RallyPoint
from rtlctl.core.destination import (
    Destination,
    DestinationKind,
    GeoPoint,
    ReturnPath,
    choose_destination,
    plan_to_destination,
    raw_degree_metric,
    scaled_degree_metric,
)
from rtlctl.core.px4_release import ReleaseQuirks
from rtlctl.core.returnlogic import (
    Airframe,
    Ending,
    Phase,
    ReturnParams,
    Rule,
    haversine_m,
    offset_deg,
)

HOME = GeoPoint(47.397742, 8.545594, 488.0)
NEW = (Rule.PX4_1_15, Rule.PX4_1_16)


def at(north_m: float, east_m: float, up_m: float = 0.0, home: GeoPoint = HOME) -> GeoPoint:
    lat, lon = offset_deg(home.lat_deg, home.lon_deg, north_m, east_m)
    return GeoPoint(lat, lon, home.alt_amsl_m + up_m)


def rally(north_m: float, east_m: float, up_m: float = 0.0, frame: int = 3) -> RallyPoint:
    p = at(north_m, east_m)
    alt = up_m if frame in (3, 6) else HOME.alt_amsl_m + up_m
    return RallyPoint(p.lat_deg, p.lon_deg, alt, frame)


def landing_mission(north_m: float, east_m: float) -> Mission:
    """Takeoff, a survey leg, DO_LAND_START, an approach 50 m short, the land item."""
    wp = at(300, 300)
    appr = at(north_m, east_m - 50)
    land = at(north_m, east_m)
    return Mission(
        (
            MissionItem(0, MavCmd.NAV_TAKEOFF, 3, HOME.lat_deg, HOME.lon_deg, 20.0),
            MissionItem(1, MavCmd.NAV_WAYPOINT, 3, wp.lat_deg, wp.lon_deg, 40.0),
            MissionItem(2, MavCmd.DO_LAND_START, 2, 0.0, 0.0, 0.0),
            MissionItem(3, MavCmd.NAV_WAYPOINT, 3, appr.lat_deg, appr.lon_deg, 20.0),
            MissionItem(4, MavCmd.NAV_LAND, 3, land.lat_deg, land.lon_deg, 0.0),
        )
    )


class Stored(TypedDict, total=False):
    """choose_destination's optional arguments: what the vehicle stores, and how it flies."""

    rally_points: Sequence[RallyPoint]
    mission: Mission | None
    vtol_in_hover: bool
    current_seq: int
    quirks: ReleaseQuirks


def choose(rule: Rule, rtl_type: int, vehicle: GeoPoint, **kw: Unpack[Stored]) -> Destination:
    return choose_destination(rule=rule, rtl_type=rtl_type, vehicle=vehicle, home=HOME, **kw)


# --------------------------------------------------------------------------- RTL_TYPE 0/1/3


@pytest.mark.parametrize("rule", list(Rule))
def test_type0_closest_rally_point_wins_and_says_why(rule: Rule) -> None:
    d = choose(rule, 0, at(150, 0, 15), rally_points=[rally(0, 300), rally(90, 0)])
    assert (d.kind, d.index) == (DestinationKind.RALLY, 1)
    assert d.reason == "rally point 2, 60 m away, closer than home at 150 m"
    assert d.north_m == pytest.approx(90, abs=0.01) and d.east_m == pytest.approx(0, abs=0.01)
    assert d.path is ReturnPath.DIRECT


@pytest.mark.parametrize("rule", list(Rule))
def test_type0_ignores_the_mission_landing(rule: Rule) -> None:
    d = choose(rule, 0, at(150, 0, 15), mission=landing_mission(140, 0))
    assert d.kind is DestinationKind.HOME


def test_no_rally_no_mission_is_home_for_every_direct_type() -> None:
    for rule in Rule:
        for t in (0, 1, 3):
            d = choose(rule, t, at(150, 40, 15))
            assert d.kind is DestinationKind.HOME and d.hazard is None
            assert d.reason.startswith("home, 155 m away")


def test_type1_prefers_a_farther_mission_landing_to_home_on_1_16() -> None:
    d = choose(Rule.PX4_1_16, 1, at(150, 0, 40), mission=landing_mission(0, 600))
    assert d.kind is DestinationKind.MISSION_LAND and d.index == 4  # the land item (v1.14+)
    assert d.path is ReturnPath.MISSION_LANDING and d.landing_items == (3, 4)
    assert "RTL_TYPE 1 prefers" in d.reason


def test_type1_closer_rally_point_beats_the_mission_landing() -> None:
    d = choose(
        Rule.PX4_1_16,
        1,
        at(150, 0, 40),
        mission=landing_mission(0, 600),
        rally_points=[rally(100, 300)],
    )
    assert (d.kind, d.index) == (DestinationKind.RALLY, 0)


def test_type1_vtol_in_hover_compares_home_too() -> None:
    mission = landing_mission(0, 600)
    plain = choose(Rule.PX4_1_16, 1, at(150, 0, 40), mission=mission)
    assert plain.kind is DestinationKind.MISSION_LAND
    hover = choose(Rule.PX4_1_16, 1, at(150, 0, 40), mission=mission, vtol_in_hover=True)
    assert hover.kind is DestinationKind.HOME


def test_type1_before_1_14_without_mission_landing_lets_home_compete() -> None:
    """PX4's code, not the reference's table: find_RTL_destination starts from home."""
    far = [rally(0, 900)]
    assert choose(Rule.PX4_1_13, 1, at(150, 0, 40), rally_points=far).kind is DestinationKind.HOME
    assert choose(Rule.PX4_1_16, 1, at(150, 0, 40), rally_points=far).kind is DestinationKind.RALLY


def test_type3_closest_of_all_three() -> None:
    kw = Stored(mission=landing_mission(0, 250), rally_points=[rally(0, -400)])
    assert choose(Rule.PX4_1_16, 3, at(0, 200, 40), **kw).kind is DestinationKind.MISSION_LAND
    assert choose(Rule.PX4_1_16, 3, at(0, -300, 40), **kw).kind is DestinationKind.RALLY
    assert choose(Rule.PX4_1_16, 3, at(20, 0, 40), **kw).kind is DestinationKind.HOME


def test_v1_13_measures_the_mission_landing_at_its_land_start() -> None:
    mission = landing_mission(0, 600)
    assert choose(Rule.PX4_1_13, 1, at(150, 0, 40), mission=mission).index == 3
    hover = choose(Rule.PX4_1_13, 1, at(150, 0, 40), mission=mission, vtol_in_hover=True)
    assert hover.index == 4


# --------------------------------------------------------------------------- metrics per release


def test_v1_11_raw_degrees_pick_differently_from_metres() -> None:
    """At 47° N a degree of longitude is 0.68 of a degree of latitude: raw degrees overweight
    east-west. Rally 1 is 100 m north of the vehicle, rally 2 80 m east: 1.16 (metres) and 1.13
    (scaled) pick rally 2, v1.11 picks rally 1."""
    v = at(1000, 1000, 40)
    points = [rally(1100, 1000), rally(1000, 1080)]
    assert choose(Rule.PX4_1_11, 0, v, rally_points=points).index == 0
    assert choose(Rule.PX4_1_13, 0, v, rally_points=points).index == 1
    assert choose(Rule.PX4_1_16, 0, v, rally_points=points).index == 1
    old = choose(Rule.PX4_1_11, 0, v, rally_points=points)
    assert any("in metres rally point 2 is closer" in n for n in old.notes)


def test_metrics_order_like_their_formulas() -> None:
    a = raw_degree_metric(47.0, 8.0, 47.001, 8.0)
    b = raw_degree_metric(47.0, 8.0, 47.0, 8.001)
    assert a == pytest.approx(b)
    assert scaled_degree_metric(47.0, 8.0, 47.0, 8.001) == pytest.approx(
        (math.cos(math.radians(47.0)) * 0.001) ** 2
    )
    assert scaled_degree_metric(0.0, 179.9995, 0.0, -179.9995) == pytest.approx(0.001**2)


def test_two_metre_threshold_on_1_14_plus_not_on_1_11() -> None:
    """Rally 999 m from the vehicle, home 1000 m: 1 m closer is not enough from v1.14."""
    v = at(1000, 0, 40)
    theta = math.radians(1.0)
    pt = rally(1000 - 999 * math.cos(theta), 999 * math.sin(theta))
    for rule in NEW:
        assert choose(rule, 0, v, rally_points=[pt]).kind is DestinationKind.HOME
    d = choose(Rule.PX4_1_11, 0, v, rally_points=[pt])
    assert d.kind is DestinationKind.RALLY and d.distance_m == pytest.approx(999, abs=0.5)


def test_rally_point_within_10_m_of_home_ignored_on_1_14_plus_only() -> None:
    v, pts = at(150, 0, 20), [rally(5, 0)]
    for rule in NEW:
        d = choose(rule, 0, v, rally_points=pts)
        assert d.kind is DestinationKind.HOME
        assert any("within 10 m of home" in n for n in d.notes)
    assert choose(Rule.PX4_1_11, 0, v, rally_points=pts).kind is DestinationKind.RALLY


# --------------------------------------------------------------------------- altitude


def test_rally_point_20_m_above_home_raises_the_return_by_20_m() -> None:
    dest = choose(Rule.PX4_1_16, 0, at(150, 0, 15), rally_points=[rally(90, 0, up_m=20)])
    assert dest.up_m == pytest.approx(20)
    params = ReturnParams.px4_defaults(Rule.PX4_1_16)
    params = ReturnParams.from_px4({"RTL_RETURN_ALT": 30, "RTL_CONE_ANG": 0}, base=params)
    plan = plan_to_destination(dest, HOME.alt_amsl_m + 15, params=params, rule=Rule.PX4_1_16)
    assert plan.return_alt_m == pytest.approx(30)  # above the rally point
    assert plan.return_alt_m + plan.destination_up_m == pytest.approx(50)  # above home
    assert plan.distance_m == pytest.approx(60, abs=0.1)
    amsl = GeoPoint(dest.point.lat_deg, dest.point.lon_deg, dest.point.alt_amsl_m)
    frame0 = choose(
        Rule.PX4_1_16,
        0,
        at(150, 0, 15),
        rally_points=[RallyPoint(amsl.lat_deg, amsl.lon_deg, amsl.alt_amsl_m, Frame.GLOBAL)],
    )
    assert frame0.up_m == pytest.approx(20)


def test_fixed_wing_return_altitude_against_the_rally_point() -> None:
    dest = choose(Rule.PX4_1_16, 0, at(600, 0, 80), rally_points=[rally(400, 0, up_m=10)])
    params = ReturnParams.px4_defaults(Rule.PX4_1_16, Airframe.FW)
    plan = plan_to_destination(
        dest, HOME.alt_amsl_m + 80, params=params, rule=Rule.PX4_1_16, airframe=Airframe.FW
    )
    assert plan.return_alt_m == pytest.approx(70)  # 80 above home = 70 above the point
    assert plan.destination is dest


# --------------------------------------------------------------------------- hazards


def test_frame_6_rally_point_is_a_hazard_that_hovers() -> None:
    pts = [rally(0, 300), rally(90, 0, frame=Frame.GLOBAL_RELATIVE_ALT_INT)]
    d = choose(Rule.PX4_1_16, 0, at(150, 0, 15), rally_points=pts)
    assert d.hazard is not None and d.path is ReturnPath.HOVER
    assert d.hazard.startswith("rally point 2 is stored in frame 6 (GLOBAL_RELATIVE_ALT_INT)")
    assert "rtlctl rally set" in d.hazard
    plan = plan_to_destination(d, HOME.alt_amsl_m + 15, params=ReturnParams(), rule=Rule.PX4_1_16)
    assert plan.phases == (Phase.HOLD,) and plan.ending is Ending.HOLD
    assert not plan.steps[0].over_home and plan.return_alt_m == pytest.approx(15)


def test_frame_6_point_irrelevant_when_the_type_ignores_rally_points() -> None:
    pts = [rally(90, 0, frame=6)]
    d = choose(Rule.PX4_1_16, 2, at(150, 0, 15), rally_points=pts, mission=landing_mission(0, 200))
    assert d.hazard is None


def test_type2_without_mission_hovers() -> None:
    d = choose(Rule.PX4_1_16, 2, at(150, 0, 15))
    assert d.path is ReturnPath.HOVER and d.hazard is not None
    assert d.hazard.startswith("RTL_TYPE 2 but no mission on the vehicle")


# --------------------------------------------------------------------------- mission paths


def test_type2_follows_the_mission_forward_to_its_landing() -> None:
    d = choose(Rule.PX4_1_16, 2, at(300, 300, 40), mission=landing_mission(0, 600), current_seq=1)
    assert d.path is ReturnPath.MISSION_FORWARD and d.kind is DestinationKind.MISSION_LAND
    assert d.mission_items == (1, 3, 4)
    assert "follows the mission from item 1 to its landing at item 4" in d.reason
    plan = plan_to_destination(d, HOME.alt_amsl_m + 40, params=ReturnParams(), rule=Rule.PX4_1_16)
    assert plan.phases[-2:] == (Phase.LAND, Phase.LANDED)


def test_type2_without_landing_flies_the_mission_backwards_then_home() -> None:
    m = landing_mission(0, 600)
    no_landing = Mission(m.items[:2])
    d = choose(Rule.PX4_1_16, 2, at(300, 300, 40), mission=no_landing, current_seq=1)
    assert d.path is ReturnPath.MISSION_REVERSE and d.kind is DestinationKind.HOME
    assert d.mission_items == (1, 0) and "backwards" in d.reason


def test_type4_takes_fewer_waypoints() -> None:
    m = landing_mission(0, 600)
    assert choose(Rule.PX4_1_16, 4, at(0, 0, 40), mission=m, current_seq=0).path is (
        ReturnPath.MISSION_REVERSE
    )
    late = choose(Rule.PX4_1_16, 4, at(0, 0, 40), mission=m, current_seq=2)
    assert late.path is ReturnPath.MISSION_FORWARD


# --------------------------------------------------------------------------- properties

offsets = st.floats(-2000, 2000, allow_nan=False)
points = st.lists(
    st.tuples(offsets, offsets, st.floats(-20, 60), st.sampled_from([0, 3])), max_size=5
)


@settings(max_examples=150, deadline=None)
@given(vn=offsets, ve=offsets, pts=points, rule=st.sampled_from(NEW))
def test_type0_never_farther_than_home(
    vn: float, ve: float, pts: list[tuple[float, float, float, int]], rule: Rule
) -> None:
    rp = [rally(n, e, u, f) for n, e, u, f in pts]
    d = choose(rule, 0, at(vn, ve, 30), rally_points=rp)
    assert d.distance_m <= d.home_distance_m + 1e-6
    if d.kind is DestinationKind.RALLY:
        assert d.distance_m + 2.0 < d.home_distance_m + 1e-6
        assert math.hypot(d.north_m, d.east_m) > 10.0 - 1e-6


@settings(max_examples=150, deadline=None)
@given(
    vn=offsets,
    ve=offsets,
    pts=points,
    rule=st.sampled_from(list(Rule)),
    rtl_type=st.sampled_from([0, 1, 3]),
    landing=st.booleans(),
    hover=st.booleans(),
)
def test_chosen_is_one_of_the_candidates(
    vn: float,
    ve: float,
    pts: list[tuple[float, float, float, int]],
    rule: Rule,
    rtl_type: int,
    landing: bool,
    hover: bool,
) -> None:
    rp = [rally(n, e, u, f) for n, e, u, f in pts]
    mission = landing_mission(-500, 500) if landing else None
    d = choose(
        rule, rtl_type, at(vn, ve, 30), rally_points=rp, mission=mission, vtol_in_hover=hover
    )
    if d.kind is DestinationKind.HOME:
        assert d.point == HOME
    elif d.kind is DestinationKind.RALLY:
        assert d.index is not None
        p = rp[d.index]
        assert (d.point.lat_deg, d.point.lon_deg) == (p.lat_deg, p.lon_deg)
        assert d.point.alt_amsl_m == pytest.approx(p.alt_amsl_m(HOME.alt_amsl_m))
    else:
        assert mission is not None and rtl_type != 0 and d.index in (3, 4)
    # the distance reported is the one to the point named
    assert d.distance_m == pytest.approx(
        haversine_m(*_ll(at(vn, ve, 30)), d.point.lat_deg, d.point.lon_deg)
    )


@settings(max_examples=100, deadline=None)
@given(vn=offsets, ve=offsets, pts=points, rule=st.sampled_from(list(Rule)))
def test_type3_is_never_farther_than_type0_in_its_metric_on_new_releases(
    vn: float, ve: float, pts: list[tuple[float, float, float, int]], rule: Rule
) -> None:
    rp = [rally(n, e, u, f) for n, e, u, f in pts]
    v = at(vn, ve, 30)
    d0 = choose(rule, 0, v, rally_points=rp, mission=landing_mission(-500, 500))
    d3 = choose(rule, 3, v, rally_points=rp, mission=landing_mission(-500, 500))
    if rule in NEW:
        assert d3.distance_m <= d0.distance_m + 1e-6


def _ll(p: GeoPoint) -> tuple[float, float]:
    return p.lat_deg, p.lon_deg


@settings(max_examples=100, deadline=None)
@given(
    pts=st.lists(
        st.tuples(offsets, offsets, st.floats(0, 60), st.sampled_from([0, 2, 3, 5, 6, 10, 11])),
        min_size=1,
        max_size=5,
    ),
    rule=st.sampled_from(list(Rule)),
    rtl_type=st.sampled_from([0, 1, 3]),
)
def test_an_unreadable_frame_is_always_a_hazard_naming_the_first_one(
    pts: list[tuple[float, float, float, int]], rule: Rule, rtl_type: int
) -> None:
    rp = [rally(n, e, u, f) for n, e, u, f in pts]
    d = choose(rule, rtl_type, at(300, 300, 30), rally_points=rp)
    bad = [i for i, p in enumerate(rp) if p.frame not in (0, 3)]
    if bad:
        assert d.hazard is not None and d.path is ReturnPath.HOVER
        assert d.hazard.startswith(f"rally point {bad[0] + 1} ")
    else:
        assert d.hazard is None and d.path is not ReturnPath.HOVER
    # the choice itself never lands on an unreadable point
    if d.kind is DestinationKind.RALLY:
        assert d.index is not None and d.index not in bad
