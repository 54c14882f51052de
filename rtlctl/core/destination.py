"""Where PX4's Return goes: home, a rally point or the mission landing (px4-reference.md §9).

PX4 picks the destination before it computes the return altitude, and every release picks it a
little differently: the distance it compares (raw degrees on v1.11, cos-scaled degrees on
v1.12–v1.13, metres from v1.14), whether a candidate must be 2 m closer, whether rally points near
home count, and which candidates each RTL_TYPE admits. This module is that step, per release, so
that `plan`, the sim, the monitor and the fallback all name the same destination.

Read from PX4's navigator (`find_RTL_destination` ≤ v1.13, `findRtlDestination` and
`setRtlTypeAndDestination` v1.14+). Where the reference page is silent, PX4's code wins:
- ≤ v1.13, RTL_TYPE 1 with no mission landing: home still competes with the rally points (the
  code starts from home); v1.14+ drops home unless nothing else exists.
- v1.11 uses the land item's position, v1.12–v1.13 the first position at or after
  DO_LAND_START (a VTOL in hover: the land item), v1.14+ the land item's.
- RTL_TYPE 2/4 compute the return altitude against home (PX4 initialises the destination to
  home and only the mission path differs).
- On v1.14+ a VTOL in fixed-wing with RTL_APPR_FORCE 1 would skip points without land approaches;
  rtlctl does not model land approaches.

The candidate selection (`pick_closest`) takes the metric and threshold as arguments so that
other autopilots' rules (ArduPilot's AP_Rally) can reuse it. No I/O: every input is an argument.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

# One definition of a position (lat, lon, AMSL), re-exported for the destination's callers.
from rtlctl.base.snapshot import GeoPoint as GeoPoint
from rtlctl.base.waypoints import Frame, Mission, MissionItem, RallyPoint
from rtlctl.core.px4_release import ReleaseQuirks, px4_quirks
from rtlctl.core.returnlogic import (
    Airframe,
    Plan,
    ReturnParams,
    Rule,
    Speeds,
    haversine_m,
    ned_from,
    plan_return,
)

# v1.14+: a candidate replaces the best only when it is this much closer (MIN_DIST_THRESHOLD).
MIN_DIST_THRESHOLD_M = 2.0
# v1.14+: rally points this close to home are ignored (MAX_DIST_FROM_HOME_FOR_LAND_APPROACHES).
RALLY_HOME_EXCLUSION_M = 10.0

# MAV_CMD values below this are NAV commands, the ones that carry a position PX4 flies to.
_NAV_CMD_LAST = 95

# What PX4 1.16 was measured to do with a rally point it cannot read (§9).
UNSAFE_FRAME_EFFECT = "PX4 1.16 was measured to hover, climb to ≈1 600 m or fly 2.6 km away"
# The quirks assumed when the caller does not name a release: PX4 1.16's (the worst case).
LEGACY_QUIRKS = px4_quirks((1, 16))


class DestinationKind(StrEnum):
    HOME = "home"
    RALLY = "rally"
    MISSION_LAND = "mission_land"


class ReturnPath(StrEnum):
    """How the vehicle gets to its destination."""

    DIRECT = "direct"  # straight there at the return altitude
    MISSION_LANDING = "mission_landing"  # straight to the landing, then its landing sequence
    MISSION_FORWARD = "mission_forward"  # RTL_TYPE 2/4: the rest of the mission to its landing
    MISSION_REVERSE = "mission_reverse"  # RTL_TYPE 2/4: the mission backwards, then home
    HOVER = "hover"  # PX4 cannot use the destination: hovers in place (measured on 1.16)


@dataclass(frozen=True)
class Candidate:
    """One place Return could go. `index`: the rally point's or land item's sequence number."""

    kind: DestinationKind
    index: int | None
    point: GeoPoint

    @property
    def label(self) -> str:
        if self.kind is DestinationKind.RALLY:
            return f"rally point {(self.index or 0) + 1}"
        if self.kind is DestinationKind.MISSION_LAND:
            return "the mission landing"
        return "home"

    @property
    def short_label(self) -> str:
        """What the dashboard shows after the arrow: "rally 2", "mission landing", "home"."""
        if self.kind is DestinationKind.RALLY:
            return f"rally {(self.index or 0) + 1}"
        return "mission landing" if self.kind is DestinationKind.MISSION_LAND else "home"


# --------------------------------------------------------------------------- metrics

# (from_lat, from_lon, to_lat, to_lon) → a number that orders candidates by closeness.
Metric = Callable[[float, float, float, float], float]


def raw_degree_metric(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """v1.11: dlat² + dlon² in raw degrees (east-west counts too much away from the equator)."""
    return (lat2 - lat1) ** 2 + (lon2 - lon1) ** 2


def scaled_degree_metric(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """v1.12–v1.13: dlat² + (cos(lat of the vehicle) · dlon)², longitude wrapped to ±180."""
    dlon = (lon2 - lon1 + 180.0) % 360.0 - 180.0
    scaled = math.cos(math.radians(lat1)) * dlon
    return (lat2 - lat1) ** 2 + scaled**2


def metre_metric(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """v1.14+: metres, as get_distance_to_next_waypoint."""
    return haversine_m(lat1, lon1, lat2, lon2)


@dataclass(frozen=True)
class Selection:
    """How a release compares candidates."""

    metric: Metric
    threshold: float  # in the metric's unit: a candidate must be this much closer
    rally_home_exclusion_m: float  # rally points within this of home are ignored; 0: none


def selection_for(rule: Rule) -> Selection:
    if rule is Rule.PX4_1_11:
        return Selection(raw_degree_metric, 0.0, 0.0)
    if rule is Rule.PX4_1_13:
        return Selection(scaled_degree_metric, 0.0, 0.0)
    return Selection(metre_metric, MIN_DIST_THRESHOLD_M, RALLY_HOME_EXCLUSION_M)


def pick_closest(
    origin: GeoPoint,
    candidates: Sequence[Candidate],
    metric: Metric,
    *,
    best: Candidate | None = None,
    best_value: float = math.inf,
    threshold: float = 0.0,
) -> tuple[Candidate | None, float]:
    """The candidate closest to `origin`, in order, replacing `best` only when `threshold` closer.

    Ties keep the earlier one, as PX4's loops do (strict `<`).
    """
    for cand in candidates:
        value = metric(origin.lat_deg, origin.lon_deg, cand.point.lat_deg, cand.point.lon_deg)
        if value + threshold < best_value:
            best, best_value = cand, value
    return best, best_value


# --------------------------------------------------------------------------- the destination


@dataclass(frozen=True)
class Destination:
    """The destination PX4's rule picks from a given position, and why."""

    kind: DestinationKind
    index: int | None  # rally point sequence (0-based) or the mission item PX4 flies to
    point: GeoPoint
    north_m: float  # from home
    east_m: float
    up_m: float  # destination altitude above home
    distance_m: float  # horizontal, from the vehicle
    home_distance_m: float  # horizontal, vehicle to home
    reason: str
    path: ReturnPath = ReturnPath.DIRECT
    rtl_type: int = 0
    hazard: str | None = None  # PX4 cannot use this destination: what and how to fix it
    mission_items: tuple[int, ...] = ()  # mission-path returns: the items flown, in order
    landing_items: tuple[int, ...] = ()  # a mission landing: the landing sequence's items
    approach_m: float = 0.0  # a mission landing: from its first waypoint to the touchdown point
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def candidate(self) -> Candidate:
        return Candidate(self.kind, self.index, self.point)

    @property
    def label(self) -> str:
        return self.candidate.label

    @property
    def short_label(self) -> str:
        return self.candidate.short_label

    @property
    def is_home(self) -> bool:
        return self.kind is DestinationKind.HOME

    @property
    def hovers(self) -> bool:
        return self.path is ReturnPath.HOVER

    @property
    def follows_mission(self) -> bool:
        return self.path in (ReturnPath.MISSION_FORWARD, ReturnPath.MISSION_REVERSE)


def _make(
    cand: Candidate,
    vehicle: GeoPoint,
    home: GeoPoint,
    reason: str,
    **extra: object,
) -> Destination:
    north, east = ned_from(home.lat_deg, home.lon_deg, cand.point.lat_deg, cand.point.lon_deg)
    return Destination(
        kind=cand.kind,
        index=cand.index,
        point=cand.point,
        north_m=north,
        east_m=east,
        up_m=cand.point.alt_amsl_m - home.alt_amsl_m,
        distance_m=_metres(vehicle, cand.point),
        home_distance_m=_metres(vehicle, home),
        reason=reason,
        **extra,  # type: ignore[arg-type]
    )


def _metres(a: GeoPoint, b: GeoPoint) -> float:
    return haversine_m(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)


def _has_position(item: MissionItem) -> bool:
    return item.command <= _NAV_CMD_LAST and not (item.lat_deg == 0.0 and item.lon_deg == 0.0)


def mission_landing_candidate(
    mission: Mission | None, home: GeoPoint, rule: Rule, *, vtol_in_hover: bool = False
) -> Candidate | None:
    """The point a release measures the mission landing by (§9 plus PX4's code, see above)."""
    if mission is None or not mission.has_landing:
        return None
    start = mission.land_start_index()
    land = mission.land_index()
    assert start is not None and land is not None
    index = land
    if rule is Rule.PX4_1_13 and not vtol_in_hover:
        index = next((i for i in range(start, land + 1) if _has_position(mission.items[i])), land)
    item = mission.items[index]
    point = GeoPoint(item.lat_deg, item.lon_deg, item.alt_amsl_m(home.alt_amsl_m))
    return Candidate(DestinationKind.MISSION_LAND, index, point)


def rally_candidates(
    points: Sequence[RallyPoint], home: GeoPoint, quirks: ReleaseQuirks = LEGACY_QUIRKS
) -> list[Candidate]:
    """The rally points this release's Return can read (≤ 1.16: frames 0 and 3), in order."""
    return [
        Candidate(
            DestinationKind.RALLY, i, GeoPoint(p.lat_deg, p.lon_deg, p.alt_amsl_m(home.alt_amsl_m))
        )
        for i, p in enumerate(points)
        if p.frame in quirks.readable_rally_frames
    ]


def unreadable_rally_points(
    points: Sequence[RallyPoint], quirks: ReleaseQuirks = LEGACY_QUIRKS
) -> list[int]:
    """0-based indexes of the rally points this release's Return cannot read."""
    return [i for i, p in enumerate(points) if p.frame not in quirks.readable_rally_frames]


def unsafe_rally_hazard(
    points: Sequence[RallyPoint], quirks: ReleaseQuirks = LEGACY_QUIRKS
) -> str | None:
    """One line naming the first rally point the release's Return cannot read, and the fix;
    None also on a release where that was never seen (a note says so instead)."""
    bad = unreadable_rally_points(points, quirks)
    if not bad or not quirks.refuses_on_quirks:
        return None
    p = points[bad[0]]
    more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
    frame = _frame_name(p.frame)
    return (
        f"rally point {bad[0] + 1}{more} is stored in frame {p.frame} ({frame}), which "
        f"{quirks.name}'s Return cannot read ({UNSAFE_FRAME_EFFECT}); re-upload the rally points "
        "with `rtlctl rally set FILE` (it writes frame 0 or 3) or clear them with "
        "`rtlctl rally clear`"
    )


def unverified_rally_note(
    points: Sequence[RallyPoint], quirks: ReleaseQuirks
) -> str | None:
    """On a release rtlctl has no reference for: the frames it would have refused, named."""
    bad = unreadable_rally_points(points, quirks)
    if not bad or quirks.refuses_on_quirks:
        return None
    frames = ", ".join(sorted({str(points[i].frame) for i in bad}))
    return (f"rally point(s) {', '.join(str(i + 1) for i in bad)} in frame {frames}, which "
            f"{quirks.name}'s Return was never seen to read ({quirks.basis}); rtlctl leaves "
            "them out of the prediction and does not refuse")


def _frame_name(frame: int) -> str:
    try:
        return Frame(frame).name
    except ValueError:
        return "unknown frame"


NO_MISSION_HAZARD = (
    "RTL_TYPE {t} but no mission on the vehicle: PX4 1.16 was measured to hover in place "
    "instead of returning; upload a mission with a landing, or set RTL_TYPE 0 "
    "(`rtlctl set-params`)"
)


def stored_hazard(
    rule: Rule, rtl_type: int, rally_points: Sequence[RallyPoint], mission: Mission | None,
    quirks: ReleaseQuirks = LEGACY_QUIRKS,
) -> str | None:
    """What makes Return unusable whatever the position, on this release: a rally point in a
    frame its Return cannot read (when RTL_TYPE reads rally points), or RTL_TYPE 2/4 (v1.14+)
    with no mission where that was measured to hover."""
    if _rally_uses(rule, rtl_type):
        hazard = unsafe_rally_hazard(rally_points, quirks)
        if hazard is not None:
            return hazard
    mission_path = rtl_type in (2, 4) and rule not in (Rule.PX4_1_11, Rule.PX4_1_13)
    if mission_path and (mission is None or not mission.items) and quirks.no_mission_hovers:
        return NO_MISSION_HAZARD.format(t=rtl_type)
    return None


def _rally_uses(rule: Rule, rtl_type: int) -> bool:
    """Whether this RTL_TYPE looks at rally points at all."""
    if rule in (Rule.PX4_1_11, Rule.PX4_1_13):
        return rtl_type != 2
    return rtl_type not in (2, 4)


def _home_only(vehicle: GeoPoint, home: GeoPoint, rtl_type: int, reason: str,
               notes: tuple[str, ...] = ()) -> Destination:
    home_c = Candidate(DestinationKind.HOME, None, home)
    return _make(home_c, vehicle, home, reason, rtl_type=rtl_type, notes=notes)


def choose_destination(
    *,
    rule: Rule,
    rtl_type: int,
    vehicle: GeoPoint,
    home: GeoPoint,
    rally_points: Sequence[RallyPoint] = (),
    mission: Mission | None = None,
    vtol_in_hover: bool = False,
    current_seq: int = 0,
    quirks: ReleaseQuirks = LEGACY_QUIRKS,
) -> Destination:
    """The destination a return started at `vehicle` goes to, under `rule` and RTL_TYPE, with
    the rally frames and RTL_TYPE values of the vehicle's release (`quirks`).

    `vtol_in_hover`: a VTOL flying as a multicopter (RTL_TYPE 1 then compares home too).
    `current_seq`: the mission item the vehicle is on (mission-path returns start there).
    """
    if not quirks.knows_rtl_type(rtl_type):
        why = quirks.unknown_rtl_type(rtl_type)
        return _home_only(vehicle, home, rtl_type, f"home, as a reference only: {why}", (why,))
    if rtl_type in (2, 4) and rule not in (Rule.PX4_1_11, Rule.PX4_1_13):
        return _mission_path(rtl_type, vehicle, home, mission, current_seq, quirks)
    uses = _rally_uses(rule, rtl_type)
    hazard = unsafe_rally_hazard(rally_points, quirks) if uses else None
    note = unverified_rally_note(rally_points, quirks) if uses else None
    if rtl_type == 5:
        dest = _rally_only(vehicle, home, rally_points, quirks)
    elif rule in (Rule.PX4_1_11, Rule.PX4_1_13):
        dest = _before_1_14(rule, rtl_type, vehicle, home, rally_points, mission, vtol_in_hover,
                            quirks)
    else:
        dest = _from_1_14(rule, rtl_type, vehicle, home, rally_points, mission, vtol_in_hover,
                          quirks)
    if note is not None:
        dest = replace(dest, notes=(*dest.notes, note))
    if hazard is not None:
        return replace(dest, hazard=hazard, path=ReturnPath.HOVER)
    return dest


def _rally_only(vehicle: GeoPoint, home: GeoPoint, rally_points: Sequence[RallyPoint],
                quirks: ReleaseQuirks) -> Destination:
    """RTL_TYPE 5 (after 1.18): straight to the closest rally point; home when there is none."""
    rallies = rally_candidates(rally_points, home, quirks)
    pick, _ = pick_closest(vehicle, rallies, metre_metric)
    if pick is None:
        return _home_only(vehicle, home, 5, "home: RTL_TYPE 5 flies to a rally point and the "
                          "vehicle has none PX4 would use")
    d = _metres(vehicle, pick.point)
    reason = f"{pick.label}, {d:.0f} m away: RTL_TYPE 5 flies to the closest rally point"
    return _finish(pick, vehicle, home, reason, 5, None, ())


def _before_1_14(
    rule: Rule,
    rtl_type: int,
    vehicle: GeoPoint,
    home: GeoPoint,
    rally_points: Sequence[RallyPoint],
    mission: Mission | None,
    vtol_in_hover: bool,
    quirks: ReleaseQuirks = LEGACY_QUIRKS,
) -> Destination:
    """find_RTL_destination: start from home; RTL_TYPE ≠ 0 considers the mission landing (forced
    unless RTL_TYPE 3); RTL_TYPE ≠ 2 then lets any strictly closer rally point win."""
    sel = selection_for(rule)
    home_c = Candidate(DestinationKind.HOME, None, home)
    best: Candidate | None = home_c
    best_value = sel.metric(vehicle.lat_deg, vehicle.lon_deg, home.lat_deg, home.lon_deg)
    landing = mission_landing_candidate(mission, home, rule, vtol_in_hover=vtol_in_hover)
    if rtl_type != 0 and landing is not None:
        value = sel.metric(
            vehicle.lat_deg, vehicle.lon_deg, landing.point.lat_deg, landing.point.lon_deg
        )
        if value < best_value or rtl_type != 3:
            best, best_value = landing, value
    rallies = rally_candidates(rally_points, home, quirks) if rtl_type != 2 else []
    best, best_value = pick_closest(
        vehicle, rallies, sel.metric, best=best, best_value=best_value, threshold=0.0
    )
    assert best is not None
    metres = "raw degrees" if rule is Rule.PX4_1_11 else "cos-scaled degrees"
    notes: list[str] = []
    if rallies or landing is not None:
        notes.append(f"{rule.label} compares {metres}, strictly closer wins")
    if rtl_type in (0, 3):  # "closest" types: say when metres would have picked another
        admitted = [home_c, *([landing] if landing is not None and rtl_type == 3 else []), *rallies]
        metre_pick, _ = pick_closest(vehicle, admitted, metre_metric)
        if metre_pick is not None and metre_pick != best:
            notes.append(
                f"in metres {metre_pick.label} is closer, but {rule.label} compares {metres}"
            )
    reason = _reason(best, vehicle, home, rtl_type, rallies, landing, home_in=True)
    return _finish(best, vehicle, home, reason, rtl_type, mission, tuple(notes))


def _from_1_14(
    rule: Rule,
    rtl_type: int,
    vehicle: GeoPoint,
    home: GeoPoint,
    rally_points: Sequence[RallyPoint],
    mission: Mission | None,
    vtol_in_hover: bool,
    quirks: ReleaseQuirks = LEGACY_QUIRKS,
) -> Destination:
    """findRtlDestination: home unless RTL_TYPE 1 (and not a VTOL in hover); the mission landing
    for RTL_TYPE 1/3 (or when home is out); rally points > 10 m from home; each 2 m closer."""
    sel = selection_for(rule)
    home_c = Candidate(DestinationKind.HOME, None, home)
    best: Candidate = home_c
    best_value = math.inf
    home_in = not (rtl_type == 1 and not vtol_in_hover)
    if home_in:
        best_value = sel.metric(vehicle.lat_deg, vehicle.lon_deg, home.lat_deg, home.lon_deg)
    landing = mission_landing_candidate(mission, home, rule, vtol_in_hover=vtol_in_hover)
    if landing is not None and (rtl_type in (1, 3) or math.isinf(best_value)):
        value = sel.metric(
            vehicle.lat_deg, vehicle.lon_deg, landing.point.lat_deg, landing.point.lon_deg
        )
        if value + sel.threshold < best_value:
            best, best_value = landing, (value if rtl_type != 0 else math.inf)
    notes: list[str] = []
    rallies: list[Candidate] = []
    for cand in rally_candidates(rally_points, home, quirks):
        if _metres(home, cand.point) > sel.rally_home_exclusion_m:
            rallies.append(cand)
        else:
            notes.append(
                f"{cand.label} is ignored: within {sel.rally_home_exclusion_m:.0f} m of home "
                f"({rule.label})"
            )
    pick, _ = pick_closest(
        vehicle, rallies, sel.metric, best=None, best_value=best_value, threshold=sel.threshold
    )
    if pick is not None:
        best = pick
    reason = _reason(best, vehicle, home, rtl_type, rallies, landing, home_in=home_in)
    return _finish(best, vehicle, home, reason, rtl_type, mission, tuple(notes))


def _finish(
    best: Candidate,
    vehicle: GeoPoint,
    home: GeoPoint,
    reason: str,
    rtl_type: int,
    mission: Mission | None,
    notes: tuple[str, ...],
) -> Destination:
    path = ReturnPath.DIRECT
    landing_items: tuple[int, ...] = ()
    approach = 0.0
    if best.kind is DestinationKind.MISSION_LAND and mission is not None:
        path = ReturnPath.MISSION_LANDING
        landing_items = landing_sequence(mission)
        approach = approach_length_m(mission, landing_items)
    return _make(
        best,
        vehicle,
        home,
        reason,
        path=path,
        rtl_type=rtl_type,
        landing_items=landing_items,
        approach_m=approach,
        notes=notes,
    )


def approach_length_m(mission: Mission, landing_items: Sequence[int]) -> float:
    """How far the landing sequence starts from where it touches down (its first and last
    waypoints): the monitor expects the descent to begin that far out, not at the point."""
    if len(landing_items) < 2:
        return 0.0
    first, last = mission.items[landing_items[0]], mission.items[landing_items[-1]]
    return haversine_m(first.lat_deg, first.lon_deg, last.lat_deg, last.lon_deg)


def landing_sequence(mission: Mission) -> tuple[int, ...]:
    """The position items of the landing pattern, DO_LAND_START to the land item."""
    start, land = mission.land_start_index(), mission.land_index()
    if start is None or land is None:
        return ()
    return tuple(i for i in range(start, land + 1) if _has_position(mission.items[i]))


def _reason(
    best: Candidate,
    vehicle: GeoPoint,
    home: GeoPoint,
    rtl_type: int,
    rallies: Sequence[Candidate],
    landing: Candidate | None,
    *,
    home_in: bool,
) -> str:
    """ "rally point 2, 62 m away, closer than home at 151 m"."""
    d = _metres(vehicle, best.point)
    d_home = _metres(vehicle, home)
    others = [c for c in (landing, *rallies) if c is not None and c != best]
    if best.kind is DestinationKind.HOME:
        if not rallies and landing is None:
            return f"home, {d:.0f} m away: no rally point or mission landing PX4 would use"
        if not others:
            return f"home, {d:.0f} m away"
        closest = min(others, key=lambda c: _metres(vehicle, c.point))
        return (
            f"home, {d:.0f} m away: closer than {closest.label} at "
            f"{_metres(vehicle, closest.point):.0f} m"
        )
    if not home_in and rtl_type == 1:
        why = f"RTL_TYPE 1 prefers rally points and the mission landing to home ({d_home:.0f} m)"
        rest = [c for c in others if c.kind is not DestinationKind.HOME]
        if rest:
            closest = min(rest, key=lambda c: _metres(vehicle, c.point))
            why += f"; closer than {closest.label} at {_metres(vehicle, closest.point):.0f} m"
        return f"{best.label}, {d:.0f} m away: {why}"
    if rtl_type != 3 and best.kind is DestinationKind.MISSION_LAND:
        return f"{best.label}, {d:.0f} m away: RTL_TYPE {rtl_type} lands on the mission's landing"
    return f"{best.label}, {d:.0f} m away, closer than home at {d_home:.0f} m"


def _mission_path(
    rtl_type: int,
    vehicle: GeoPoint,
    home: GeoPoint,
    mission: Mission | None,
    current_seq: int,
    quirks: ReleaseQuirks = LEGACY_QUIRKS,
) -> Destination:
    """RTL_TYPE 2/4 (v1.14+): the mission forward to its landing, or backwards to home (with no
    mission: measured to hover on 1.16; elsewhere straight home, said to be unverified)."""
    items = mission.items if mission is not None else ()
    has_landing = mission is not None and mission.has_landing
    current = max(0, min(current_seq, max(len(items) - 1, 0)))
    forward = has_landing
    if rtl_type == 4 and has_landing and mission is not None:
        start = mission.land_start_index() or 0
        forward = (start - current) < current  # reverseIsFurther
    if forward and mission is not None:
        land = mission.land_index()
        assert land is not None
        landing = mission_landing_candidate(mission, home, Rule.PX4_1_16)
        assert landing is not None
        seq = tuple(i for i in range(current, land + 1) if _has_position(items[i]))
        reason = (
            f"RTL_TYPE {rtl_type}: follows the mission from item {current} to its landing at "
            f"item {land} ({len(seq)} waypoints), not a straight return"
        )
        landing_items = landing_sequence(mission)
        return _make(
            landing,
            vehicle,
            home,
            reason,
            path=ReturnPath.MISSION_FORWARD,
            rtl_type=rtl_type,
            mission_items=seq,
            landing_items=landing_items,
            approach_m=approach_length_m(mission, landing_items),
            notes=(_from_item(current),),
        )
    home_c = Candidate(DestinationKind.HOME, None, home)
    if not items and not quirks.no_mission_hovers:
        note = (f"RTL_TYPE {rtl_type} with no mission: {quirks.name} was not measured there; "
                "PX4's code then returns home")
        return _home_only(vehicle, home, rtl_type, f"home: RTL_TYPE {rtl_type} with no mission "
                          "to follow", (note,))
    if not items:
        return _make(
            home_c,
            vehicle,
            home,
            f"RTL_TYPE {rtl_type} with no mission: nothing to follow",
            path=ReturnPath.HOVER,
            rtl_type=rtl_type,
            hazard=NO_MISSION_HAZARD.format(t=rtl_type),
        )
    seq = tuple(i for i in range(current, -1, -1) if _has_position(items[i]))
    reason = (
        f"RTL_TYPE {rtl_type}: flies the mission backwards from item {current} "
        f"({len(seq)} waypoints), then home"
    )
    return _make(
        home_c,
        vehicle,
        home,
        reason,
        path=ReturnPath.MISSION_REVERSE,
        rtl_type=rtl_type,
        mission_items=seq,
        notes=(_from_item(current),),
    )


def _from_item(current: int) -> str:
    return (
        f"the mission path is predicted from mission item {current}; PX4 goes on from the item "
        "it is flying when Return starts"
    )


def plan_to_destination(
    dest: Destination,
    vehicle_alt_amsl_m: float,
    *,
    params: ReturnParams,
    rule: Rule,
    airframe: Airframe = Airframe.MC,
    in_fixed_wing: bool | None = None,
    speeds: Speeds | None = None,
) -> Plan:
    """The return to `dest`: its distance and the altitude above *it* feed the altitude rule (§9:
    a rally point 20 m above home raises the return by 20 m). RTL_TYPE 2/4 measure against home,
    as PX4 does, whatever the mission path's end."""
    ref_alt = dest.point.alt_amsl_m
    distance = dest.distance_m
    if dest.follows_mission or (dest.hovers and dest.is_home):
        ref_alt = dest.point.alt_amsl_m - dest.up_m  # home's altitude
        distance = dest.home_distance_m
    return plan_return(
        distance_m=distance,
        altitude_m=vehicle_alt_amsl_m - ref_alt,
        params=params,
        rule=rule,
        airframe=airframe,
        in_fixed_wing=in_fixed_wing,
        speeds=speeds,
        destination=dest,
    )
