"""Release facts, not extrapolation (issue 17 part 4): which PX4 release's Return cannot read a
rally point's frame, which RTL_TYPE values exist, and what rtlctl says for a release it does not
know. Pure rules: unit and property tests."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtlctl.base.waypoints import RallyPoint
from rtlctl.core.destination import (
    Destination,
    DestinationKind,
    GeoPoint,
    ReturnPath,
    choose_destination,
    stored_hazard,
)
from rtlctl.core.planning import VehicleFacts, choose_rule
from rtlctl.core.px4_release import (
    FRAME_KEPT_UP_TO,
    KNOWN_RELEASES,
    NEWEST_KNOWN,
    px4_quirks,
    rally_readback_equal,
)
from rtlctl.core.returnlogic import Rule, offset_deg, rule_for_release, version_for_release

HOME = GeoPoint(47.397742, 8.545594, 488.0)


def at(north_m: float, east_m: float, alt_amsl_m: float = 508.0) -> GeoPoint:
    lat, lon = offset_deg(HOME.lat_deg, HOME.lon_deg, north_m, east_m)
    return GeoPoint(lat, lon, alt_amsl_m)


def rally(north_m: float, east_m: float, frame: int, up_m: float = 20.0) -> RallyPoint:
    p = at(north_m, east_m)
    return RallyPoint(p.lat_deg, p.lon_deg, up_m if frame in (3, 6) else HOME.alt_amsl_m + up_m,
                      frame)


def dest(release: tuple[int, int] | None, rtl_type: int, points: tuple[RallyPoint, ...],
         vehicle: GeoPoint | None = None) -> Destination:
    rule = rule_for_release(*release) if release is not None else Rule.PX4_1_16
    return choose_destination(rule=rule, rtl_type=rtl_type, vehicle=vehicle or at(150, 0),
                              home=HOME, rally_points=points, quirks=px4_quirks(release))


def test_frame_6_is_the_1_16_hazard_and_names_how_to_fix_it() -> None:
    d = dest((1, 16), 0, (rally(90, 0, 6),))
    assert d.hovers and d.hazard is not None
    assert "frame 6" in d.hazard and "PX4 1.16" in d.hazard and "rtlctl rally set" in d.hazard


@pytest.mark.parametrize("release", [(1, 11), (1, 13), (1, 15), (1, 16)])
def test_every_release_up_to_1_16_keeps_the_frame(release: tuple[int, int]) -> None:
    assert px4_quirks(release).frames_kept
    assert stored_hazard(rule_for_release(*release), 0, (rally(90, 0, 6),), None,
                         px4_quirks(release)) is not None


def test_px4_1_18_flies_to_a_frame_6_rally_point() -> None:
    """§10: a frame-3 upload reads back as frame 6, and PX4 main flies there and lands."""
    d = dest((1, 18), 0, (rally(90, 0, 6),))
    assert d.hazard is None and not d.hovers
    assert (d.kind, d.index) == (DestinationKind.RALLY, 0)
    assert d.up_m == pytest.approx(20.0)
    assert px4_quirks((1, 18)).verified


def test_frame_5_is_amsl_on_1_18() -> None:
    d = dest((1, 18), 0, (rally(90, 0, 5, up_m=30.0),))
    assert d.kind is DestinationKind.RALLY and d.up_m == pytest.approx(30.0)


def test_a_newer_release_is_unverified_applies_the_newest_rule_and_refuses_nothing() -> None:
    q = px4_quirks((1, 20))
    assert not q.verified and not q.refuses_on_quirks
    assert "newer than any release rtlctl knows" in q.basis and "1.18" in q.basis
    assert rule_for_release(1, 20) is rule_for_release(*NEWEST_KNOWN)
    # a frame it has never seen there (10: terrain) is named, not refused
    d = dest((1, 20), 0, (rally(90, 0, 10),))
    assert d.hazard is None and not d.hovers
    assert any("does not refuse" in n for n in d.notes)
    facts = VehicleFacts("PX4", version_for_release(1, 20, 0))
    assert "unverified" in choose_rule(facts, None).source


def test_rtl_type_2_without_mission_hovers_on_1_16_only() -> None:
    assert stored_hazard(Rule.PX4_1_16, 2, (), None, px4_quirks((1, 16))) is not None
    assert stored_hazard(Rule.PX4_1_16, 2, (), None, px4_quirks((1, 18))) is None
    d = dest((1, 18), 2, ())
    assert d.is_home and not d.hovers and d.notes


def test_rtl_type_5_flies_to_the_closest_rally_point() -> None:
    points = (rally(-300, 0, 3), rally(120, 10, 6))
    d = dest((1, 18), 5, points)
    assert (d.kind, d.index) == (DestinationKind.RALLY, 1) and d.path is ReturnPath.DIRECT
    assert dest((1, 18), 5, ()).is_home


@pytest.mark.parametrize(("release", "value"), [((1, 16), 5), ((1, 18), 6), ((1, 13), 4)])
def test_an_unknown_rtl_type_is_named_not_guessed(release: tuple[int, int], value: int) -> None:
    d = dest(release, value, (rally(90, 0, 3),))
    assert d.is_home and d.hazard is None
    assert any(f"RTL_TYPE {value} is not a value rtlctl knows" in n for n in d.notes)
    assert not px4_quirks(release).knows_rtl_type(value)


def test_rtl_type_values_per_release() -> None:
    assert sorted(px4_quirks((1, 14)).rtl_types) == [0, 1, 2, 3]
    assert sorted(px4_quirks((1, 16)).rtl_types) == [0, 1, 2, 3, 4]
    assert sorted(px4_quirks((1, 18)).rtl_types) == [0, 1, 2, 3, 4, 5]


def test_readback_accepts_the_frame_px4_reports() -> None:
    new, old = px4_quirks((1, 18)), px4_quirks((1, 16))
    assert rally_readback_equal(3, 6, new) and rally_readback_equal(0, 5, new)
    assert not rally_readback_equal(3, 5, new) and not rally_readback_equal(0, 6, new)
    assert not rally_readback_equal(3, 6, old) and rally_readback_equal(3, 3, old)


@given(st.tuples(st.integers(1, 1), st.integers(0, 40)), st.sampled_from([0, 3, 5, 6, 10]))
def test_only_a_verified_frame_keeping_release_refuses(release: tuple[int, int],
                                                       frame: int) -> None:
    """Property: a rally-frame refusal needs a release that keeps the frame (≤ 1.16) and a
    frame its Return cannot read; nothing else refuses."""
    q = px4_quirks(release)
    hazard = stored_hazard(rule_for_release(*release), 0, (rally(90, 0, frame),), None, q)
    refuses = release <= FRAME_KEPT_UP_TO and frame not in (0, 3) and q.refuses_on_quirks
    assert (hazard is not None) == refuses
    if release in KNOWN_RELEASES or release > NEWEST_KNOWN:
        assert q.verified == (release in KNOWN_RELEASES)


def test_unknown_release_keeps_the_worst_case() -> None:
    q = px4_quirks(None)
    assert q.refuses_on_quirks and q.frames_kept
    assert stored_hazard(Rule.PX4_1_16, 0, (rally(90, 0, 6),), None, q) is not None


def test_the_list_cache_is_keyed_by_vehicle_and_id_and_never_caches_id_0() -> None:
    from rtlctl.vehicle.stored import ListCache

    cache = ListCache()
    a, b = ("udpin://127.0.0.1:1", 1), ("udpin://127.0.0.1:1", 2)
    cache.put(a, 2, 0xBEEF, ({"seq": 0},))
    cache.put(a, 2, 0, ({"seq": 9},))  # no id: says nothing about the content
    assert cache.get(a, 2, 0xBEEF) == ({"seq": 0},)
    assert cache.get(a, 2, 0) is None and cache.get(b, 2, 0xBEEF) is None
    assert cache.get(a, 0, 0xBEEF) is None  # another list type
    assert cache.get(a, 2, 0xBEF0) is None  # the list changed: a new id
    cache.forget(a)
    assert cache.get(a, 2, 0xBEEF) is None
