"""What `rtlctl plan` (and the checklist's return_altitude step) predicts, from plain inputs.

returnlogic owns the rules; this module only decides *which* inputs feed them — which rule (the
autopilot's release, `--rule`, or the seed page), which parameters (the vehicle's, a profile's,
or defaults, and it records which), which speeds — so the user can see where every number came
from. No I/O: the vehicle-facing gathering is in `rtlctl.flows.gather`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from rtlctl.base.errors import RefusedError, UsageError
from rtlctl.base.inputs import MAX_DISTANCE_M, decimal
from rtlctl.base.snapshot import Snapshot, VtolState
from rtlctl.base.waypoints import Mission, RallyPoint
from rtlctl.core import arducopter_rtl
from rtlctl.core.autopilots import autopilot_for
from rtlctl.core.destination import (
    LEGACY_QUIRKS,
    Destination,
    DestinationKind,
    GeoPoint,
    ReturnPath,
    choose_destination,
    plan_to_destination,
)
from rtlctl.core.px4_release import ReleaseQuirks, px4_quirks
from rtlctl.core.returnlogic import (
    PX4_RULES,
    RETURN_PARAM_NAMES,
    Airframe,
    Phase,
    Plan,
    ReturnParams,
    Rule,
    Speeds,
    haversine_m,
    ned_from,
    offset_deg,
    plan_return,
    release_from_version,
)

RULE_NAMES = tuple(r.value for r in PX4_RULES)

# Speed parameter → Speeds field. Only the time estimate uses these, never an altitude.
SPEED_PARAMS: dict[str, str] = {
    "MPC_XY_CRUISE": "cruise_m_s",
    "MPC_Z_V_AUTO_UP": "climb_m_s",
    "MPC_Z_V_AUTO_DN": "descent_m_s",
    "MPC_LAND_SPEED": "land_m_s",
    "FW_AIRSPD_TRIM": "fw_cruise_m_s",
    "FW_T_CLMB_MAX": "fw_climb_m_s",
    "FW_T_SINK_MIN": "fw_sink_m_s",
    "VT_B_TRANS_DUR": "transition_s",
}

# Parameters a plan reads: Return's own and the speeds above.
# RTL_TYPE: which destinations Return considers (px4-reference.md §9).
PLAN_PARAM_NAMES: tuple[str, ...] = (*RETURN_PARAM_NAMES, "RTL_TYPE", *SPEED_PARAMS)


def parse_rule(text: str) -> Rule:
    """`--rule` text → Rule, or a one-line UsageError listing the accepted names."""
    value = text.strip().lower()
    aliases = {"1.11": "px4-1.11", "1.13": "px4-1.13", "1.15": "px4-1.15", "1.16": "px4-1.16"}
    value = aliases.get(value, value)
    try:
        if value not in RULE_NAMES:
            raise ValueError(value)
        return Rule(value)
    except ValueError:
        raise UsageError(
            f"--rule {text!r} is not a known rule; use one of {', '.join(RULE_NAMES)}"
        ) from None


_OTHER_AIRFRAMES = {Airframe.MC: ("FW_", "VT_"), Airframe.FW: ("MPC_", "VT_"), Airframe.VTOL: ()}


def names_for_airframe(names: tuple[str, ...], airframe: Airframe) -> tuple[str, ...]:
    """The plan's parameters this airframe can have: a quad has no FW_* or VT_* speeds, a
    plane no MPC_* (asking PX4 for a name it lacks costs a timeout: it never answers)."""
    skip = _OTHER_AIRFRAMES.get(airframe, ())
    return tuple(n for n in names if not n.startswith(skip)) if skip else names


def parse_airframe(text: str) -> Airframe:
    try:
        return Airframe(text.strip().lower())
    except ValueError:
        raise UsageError(f"--vehicle {text!r} is not a vehicle type; use mc, fw or vtol") from None


def parse_from(text: str) -> tuple[float, float, float]:
    """`--from N,E,UP` (metres from home) → floats, or a one-line UsageError."""
    parts = [decimal(p) for p in text.split(",")]
    if len(parts) != 3 or any(p is None for p in parts):
        raise UsageError(
            f"--from {text!r}: expected NORTH,EAST,UP as finite numbers of metres from home, "
            "e.g. --from 150,0,20"
        )
    north, east, up = (float(p) for p in parts if p is not None)
    if not all(math.isfinite(v) and abs(v) <= MAX_DISTANCE_M for v in (north, east, up)):
        raise UsageError(
            f"--from {text!r}: every value must be a number of metres within ±{MAX_DISTANCE_M:g}"
        )
    if up < 0:
        raise UsageError(f"--from {text!r}: UP is below home; give the altitude above home (≥ 0)")
    return north, east, up


@dataclass(frozen=True)
class VehicleFacts:
    """What the autopilot says it is (from HEARTBEAT and AUTOPILOT_VERSION)."""

    autopilot: str = "PX4"  # "PX4", "ArduPilot", "other"
    flight_sw_version: int = 0  # 0: unknown
    airframe: Airframe = Airframe.MC
    in_fixed_wing: bool = False  # VTOL currently flying as a plane

    @property
    def release(self) -> tuple[int, int, int] | None:
        if autopilot_for(self.autopilot) is None:
            return None
        return release_from_version(self.flight_sw_version)

    @property
    def release_text(self) -> str | None:
        r = self.release
        return None if r is None else f"{r[0]}.{r[1]}.{r[2]}"

    @property
    def label(self) -> str:
        """"PX4 1.16.0", "ArduCopter 4.6.3": the firmware as its crews name it."""
        family = autopilot_for(self.autopilot)
        if family is None:
            return self.autopilot
        return family.label(self.airframe.value, self.release_text)

    @property
    def known_rule(self) -> Rule | None:
        """The rule this autopilot flies, when rtlctl knows its family and release."""
        family = autopilot_for(self.autopilot)
        return None if family is None else family.rule_for(self.flight_sw_version)

    @property
    def quirks(self) -> ReleaseQuirks:
        """The destination facts of this PX4's release (px4_release); unknown: the worst."""
        r = self.release
        return px4_quirks(None if r is None else (r[0], r[1]))

    @property
    def plan_param_names(self) -> tuple[str, ...]:
        family = autopilot_for(self.autopilot)
        return family.plan_param_names if family is not None and family.plan_param_names else (
            PLAN_PARAM_NAMES)


@dataclass(frozen=True)
class RuleChoice:
    rule: Rule
    source: str  # why this rule, as a phrase: "chosen by --rule", "the vehicle runs PX4 1.16.0"


SEED_FOR_PLAN = "release unknown, give --rule"
SEED_FOR_FALLBACK = "the fallback's default"  # issue 5: the fallback flies the seed page


def choose_rule(
    facts: VehicleFacts | None, override: Rule | None, seed_source: str = SEED_FOR_PLAN
) -> RuleChoice:
    """The one place a rule is chosen: `--rule` wins, then the PX4 release, else the seed page.

    `plan` and the fallback differ only in how they explain the seed page (`seed_source`).
    """
    own = facts.known_rule if facts is not None else None
    if own is not None and not own.is_px4 and override is not None and override is not own:
        assert facts is not None
        raise UsageError(
            f"--rule {override.value}: {facts.label} flies its own rule ({own.label}), not a "
            "PX4 release's; drop --rule"
        )
    if override is not None:
        return RuleChoice(override, "chosen by --rule")
    if facts is not None and own is not None:
        if own.is_px4 and facts.release is not None and not facts.quirks.verified:
            return RuleChoice(own, f"the vehicle runs {facts.label}, rule unverified for it")
        return RuleChoice(own, f"the vehicle runs {facts.label}")
    return RuleChoice(Rule.SEED, seed_source)


@dataclass(frozen=True)
class ParamSources:
    """The values a plan used and where each came from (vehicle / profile / default)."""

    values: dict[str, float]
    source: dict[str, str]  # name → "vehicle", "profile", "default"


def merge_param_values(
    vehicle: Mapping[str, float] | None, profile: Mapping[str, float] | None,
    names: tuple[str, ...] = PLAN_PARAM_NAMES,
) -> ParamSources:
    """The vehicle's values win; names it lacks come from the profile (issue 5's order)."""
    values: dict[str, float] = {}
    source: dict[str, str] = {}
    for name in names:
        if vehicle is not None and name in vehicle:
            values[name], source[name] = float(vehicle[name]), "vehicle"
        elif profile is not None and name in profile:
            values[name], source[name] = float(profile[name]), "profile"
    return ParamSources(values, source)


def return_params_for(values: Mapping[str, float], rule: Rule, airframe: Airframe) -> ReturnParams:
    """Defaults of the rule's release, overridden by the values given."""
    return ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(rule, airframe))


def speeds_from_params(values: Mapping[str, float]) -> Speeds:
    """Speeds for the time estimate; names missing or non-positive keep returnlogic's defaults."""
    changes: dict[str, float] = {}
    for name, attr in SPEED_PARAMS.items():
        v = values.get(name)
        if v is not None and math.isfinite(v) and v > 0:
            changes[attr] = float(v)
    return Speeds(**changes)


@dataclass(frozen=True)
class Start:
    """Where the return would start: horizontal distance and altitude above home."""

    distance_m: float
    altitude_m: float
    north_m: float | None = None
    east_m: float | None = None
    # horizontal velocity: ArduCopter's return starts from its stopping point
    velocity_ne_m_s: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class PlanReport:
    """Everything `plan` shows: the autopilot's plan and the fallback's, with their sources."""

    start: Start
    facts: VehicleFacts | None  # None offline
    rule_choice: RuleChoice
    plan: Plan
    fallback_rule_choice: RuleChoice
    fallback_plan: Plan
    params: ParamSources
    speeds: Speeds
    offline: bool
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def destination(self) -> Destination | None:
        return self.plan.destination

    @property
    def fallback_same(self) -> bool:
        return _plans_equal(self.plan, self.fallback_plan)


def _plans_equal(a: Plan, b: Plan) -> bool:
    return (
        a.rule is b.rule
        and math.isclose(a.return_alt_m, b.return_alt_m, abs_tol=1e-6)
        and a.phases == b.phases
        and a.ending is b.ending
    )


@dataclass(frozen=True)
class Places:
    """What the destination step needs besides the rule: where home and the vehicle are, and
    the rally points and mission the vehicle holds (or the files given offline)."""

    home: GeoPoint
    vehicle: GeoPoint
    rally_points: tuple[RallyPoint, ...] = ()
    mission: Mission | None = None
    current_seq: int = 0


def rtl_type_of(values: Mapping[str, float]) -> int:
    """RTL_TYPE as PX4 holds it; 0 (home and rally points) when the vehicle lacks it."""
    v = values.get("RTL_TYPE")
    return round(v) if v is not None and math.isfinite(v) else 0


def needs_rally_points(rtl_type: int) -> bool:
    """RTL_TYPE 2 and 4 follow the mission and never look at rally points."""
    return rtl_type not in (2, 4)


def needs_mission(rtl_type: int) -> bool:
    """RTL_TYPE 0 ignores the mission landing; every other type reads the mission."""
    return rtl_type != 0


def fallback_destination(dest: Destination) -> Destination:
    """The fallback flies straight to PX4's destination (it flies no mission path); where PX4
    would hover (a frame-6 rally point, RTL_TYPE 2 without mission) it flies to what PX4's rule
    picks among the usable points instead — the hazard is PX4's, not the fallback's."""
    if dest.path is ReturnPath.DIRECT:
        return dest
    return replace(dest, path=ReturnPath.DIRECT, hazard=None, mission_items=(), landing_items=())


def build_report(
    *,
    start: Start,
    facts: VehicleFacts | None,
    airframe: Airframe,
    in_fixed_wing: bool,
    vehicle_params: Mapping[str, float] | None,
    profile_params: Mapping[str, float] | None,
    rule_override: Rule | None,
    places: Places | None = None,
) -> PlanReport:
    """The autopilot's plan and the fallback's plan from the same start and parameters.

    With `places` the plan goes to the destination PX4's rule picks (home, a rally point, the
    mission landing) and its altitude is measured against it; without, to home. ArduCopter's
    rule (arducopter_rtl) plans to home: its rally points are not taken into account yet.
    """
    choice = choose_rule(facts, rule_override)
    if not choice.rule.is_px4:
        return _arducopter_report(start, facts, vehicle_params, profile_params, choice, places)
    sources = merge_param_values(vehicle_params, profile_params)
    speeds = speeds_from_params(sources.values)
    fb_choice = choose_rule(facts, rule_override, SEED_FOR_FALLBACK)
    dest: Destination | None = None
    quirks = facts.quirks if facts is not None else LEGACY_QUIRKS
    if places is not None:
        dest = choose_destination(
            rule=choice.rule,
            rtl_type=rtl_type_of(sources.values),
            vehicle=places.vehicle,
            home=places.home,
            rally_points=places.rally_points,
            mission=places.mission,
            vtol_in_hover=airframe is Airframe.VTOL and not in_fixed_wing,
            current_seq=places.current_seq,
            quirks=quirks,
        )

    def make(rule: Rule, to: Destination | None = None) -> Plan:
        params = return_params_for(sources.values, rule, airframe)
        if to is not None and places is not None:
            return plan_to_destination(
                to, places.vehicle.alt_amsl_m, params=params, rule=rule, airframe=airframe,
                in_fixed_wing=in_fixed_wing, speeds=speeds,
            )
        return plan_return(
            distance_m=start.distance_m,
            altitude_m=start.altitude_m,
            params=params,
            rule=rule,
            airframe=airframe,
            in_fixed_wing=in_fixed_wing,
            speeds=speeds,
        )

    notes: list[str] = []
    missing = [n for n in ReturnParams.PX4_NAMES if n not in sources.values]
    if missing:
        notes.append(f"not given, using {choice.rule.value} defaults: {', '.join(missing)}")
    if facts is not None and facts.autopilot != "PX4":
        notes.append(f"autopilot is {facts.autopilot}, not PX4: the prediction assumes PX4 rules")
    if dest is not None:
        notes += dest.notes
    unverified = facts is not None and facts.release is not None and not quirks.verified
    if unverified and not any(quirks.basis in n for n in notes):
        notes.append(quirks.basis)
    return PlanReport(
        start=start,
        facts=facts,
        rule_choice=choice,
        plan=make(choice.rule, dest),
        fallback_rule_choice=fb_choice,
        fallback_plan=make(fb_choice.rule, None if dest is None else fallback_destination(dest)),
        params=sources,
        speeds=speeds,
        offline=facts is None,
        notes=tuple(notes),
    )


def _arducopter_report(
    start: Start,
    facts: VehicleFacts | None,
    vehicle_params: Mapping[str, float] | None,
    profile_params: Mapping[str, float] | None,
    choice: RuleChoice,
    places: Places | None = None,
) -> PlanReport:
    """ArduCopter's RTL (rtlctl.core.arducopter_rtl), from the stopping point, to home or the rally
    point AP_Rally picks; the fallback flies the same plan in GUIDED, so both are one plan.
    Altitudes stay above home, as ArduCopter measures them (a rally point's altitude enters the
    rule as the destination altitude), so the destination's `up_m` is 0."""
    names = facts.plan_param_names if facts is not None else PLAN_PARAM_NAMES
    sources = merge_param_values(vehicle_params, profile_params, names)
    params = arducopter_rtl.ArduCopterParams.from_ardupilot(sources.values)
    dest = _ardupilot_destination(places, sources.values)
    goal_n, goal_e = (0.0, 0.0) if dest is None else (dest.north_m, dest.east_m)
    distance = start.distance_m if dest is None else dest.distance_m
    origin = distance
    if start.north_m is not None and start.east_m is not None:
        sn, se = arducopter_rtl.stopping_point(start.north_m, start.east_m,
                                               *start.velocity_ne_m_s, params.accel_m_s2)
        origin = math.hypot(sn - goal_n, se - goal_e)
    plan = arducopter_rtl.plan_return(
        distance_m=distance, altitude_m=start.altitude_m, params=params,
        origin_distance_m=origin, destination_alt_m=0.0 if dest is None else dest.notes_alt_m)
    if dest is not None:
        plan = replace(plan, destination=dest.destination)
    notes: list[str] = []
    core = (("RTL_ALT", "RTL_ALT_M"), ("RTL_CONE_SLOPE",), ("RTL_CLIMB_MIN", "RTL_CLIMB_MIN_M"),
            ("RTL_ALT_FINAL", "RTL_ALT_FINAL_M"), ("RTL_LOIT_TIME",))
    missing = [n[0] for n in core if not any(x in sources.values for x in n)]
    if missing:
        notes.append(f"not given, using ArduCopter defaults: {', '.join(missing)}")
    speeds = Speeds(climb_m_s=params.climb_speed_m_s, cruise_m_s=params.return_speed_m_s,
                    descent_m_s=params.descent_speed_m_s, land_m_s=params.land_speed_m_s)
    return PlanReport(start=start, facts=facts, rule_choice=choice, plan=plan,
                      fallback_rule_choice=choice, fallback_plan=plan, params=sources,
                      speeds=speeds, offline=facts is None, notes=tuple(notes))


@dataclass(frozen=True)
class _ApDestination:
    destination: Destination  # as the monitor, dashboard and fallback read it
    north_m: float
    east_m: float
    distance_m: float
    notes_alt_m: float  # the rally point's altitude above home (the rule's destination altitude)


def _ardupilot_destination(
    places: Places | None, values: Mapping[str, float]
) -> _ApDestination | None:
    """AP_Rally's pick (arducopter_rtl.choose_destination: RALLY_LIMIT_KM, RALLY_INCL_HOME);
    None for home."""
    if places is None or not places.rally_points:
        return None
    home, vehicle = places.home, places.vehicle
    pick = arducopter_rtl.choose_destination(
        vehicle.lat_deg, vehicle.lon_deg, (home.lat_deg, home.lon_deg, home.alt_amsl_m),
        places.rally_points, limit_km=float(values.get("RALLY_LIMIT_KM", 0.3)),
        include_home=round(values.get("RALLY_INCL_HOME", 1)) != 0)
    if pick.rally_index is None:
        return None
    north, east = ned_from(home.lat_deg, home.lon_deg, pick.lat_deg, pick.lon_deg)
    distance = haversine_m(vehicle.lat_deg, vehicle.lon_deg, pick.lat_deg, pick.lon_deg)
    dest = Destination(
        kind=DestinationKind.RALLY, index=pick.rally_index,
        point=GeoPoint(pick.lat_deg, pick.lon_deg, home.alt_amsl_m),  # lands at ground level
        north_m=north, east_m=east, up_m=0.0, distance_m=distance,
        home_distance_m=haversine_m(vehicle.lat_deg, vehicle.lon_deg, home.lat_deg,
                                    home.lon_deg),
        reason=f"ArduCopter's AP_Rally: {pick.reason}, not home",
    )
    return _ApDestination(dest, north, east, distance, pick.alt_m)


def start_from_snapshot(snap: Snapshot) -> Start:
    """Where a return started now would begin; RefusedError when position or home is unknown.

    The altitude is measured against the destination (home) as PX4 does: AMSL minus home AMSL.
    """
    if snap.position is None or snap.home is None:
        missing = " and ".join(
            w for w, v in (("position", snap.position), ("home", snap.home)) if v is None
        )
        raise RefusedError(
            f"cannot plan the return: the vehicle has sent no {missing} yet; wait for a GPS fix "
            "and a home position (or plan offline with --from N,E,UP)"
        )
    pos, home = snap.position, snap.home
    distance = haversine_m(home.lat_deg, home.lon_deg, pos.lat_deg, pos.lon_deg)
    altitude = pos.alt_amsl_m - home.alt_amsl_m
    if not math.isfinite(altitude):
        altitude = snap.alt_rel_m if snap.alt_rel_m is not None else 0.0
    north, east = ned_from(home.lat_deg, home.lon_deg, pos.lat_deg, pos.lon_deg)
    vel = snap.velocity_ned_m_s
    return Start(distance, altitude, north, east, (vel[0], vel[1]) if vel else (0.0, 0.0))


def report_from_snapshot(
    snap: Snapshot,
    facts: VehicleFacts,
    vehicle_params: Mapping[str, float],
    *,
    profile_params: Mapping[str, float] | None = None,
    rule_override: Rule | None = None,
    rally_points: tuple[RallyPoint, ...] = (),
    mission: Mission | None = None,
) -> PlanReport:
    """The plan from the vehicle's state right now (what `rtlctl plan` shows online), to the
    destination PX4 picks among home and the rally points and mission given."""
    in_fw = facts.in_fixed_wing or (
        facts.airframe is Airframe.VTOL and snap.vtol_state is VtolState.FW
    )
    report = build_report(
        start=start_from_snapshot(snap),
        facts=facts,
        airframe=facts.airframe,
        in_fixed_wing=in_fw,
        vehicle_params=vehicle_params,
        profile_params=profile_params,
        rule_override=rule_override,
        places=places_from_snapshot(snap, rally_points, mission),
    )
    if snap.on_ground or not (snap.in_air or snap.armed):
        # px4-reference.md §2/§8: on the ground PX4 accepts Return and does nothing (so does
        # ArduCopter, ardupilot-reference.md).
        report = replace(report, notes=(ON_GROUND_NOTE.replace("PX4", facts.label)
                                        if facts.autopilot != "PX4" else ON_GROUND_NOTE,
                                        *report.notes))
    return report


def places_from_snapshot(
    snap: Snapshot, rally_points: tuple[RallyPoint, ...], mission: Mission | None
) -> Places | None:
    if snap.position is None or snap.home is None:
        return None
    pos, home = snap.position, snap.home
    alt = pos.alt_amsl_m
    if not math.isfinite(alt):
        alt = home.alt_amsl_m + (snap.alt_rel_m or 0.0)
    return Places(
        home=GeoPoint(home.lat_deg, home.lon_deg, home.alt_amsl_m),
        vehicle=GeoPoint(pos.lat_deg, pos.lon_deg, alt),
        rally_points=rally_points,
        mission=mission,
    )


ON_GROUND_NOTE = (
    "the vehicle is on the ground: PX4 does not start a return while landed; to see the return "
    "from out there, plan it offline with --from N,E,UP"
)


def start_from_offset(north_m: float, east_m: float, up_m: float) -> Start:
    return Start(math.hypot(north_m, east_m), up_m, north_m, east_m)


def report_from_offset(
    offset: tuple[float, float, float],
    facts: VehicleFacts,
    vehicle_params: Mapping[str, float],
    *,
    rule_override: Rule | None = None,
    home: GeoPoint | None = None,
    rally_points: tuple[RallyPoint, ...] = (),
    mission: Mission | None = None,
) -> PlanReport:
    """The vehicle's rule and parameters, but a return started at `offset` (N, E, UP from home);
    with `home`, to the destination PX4 would pick from there among the rally points and
    mission given."""
    places = None
    if home is not None:
        lat, lon = offset_deg(home.lat_deg, home.lon_deg, offset[0], offset[1])
        vehicle = GeoPoint(lat, lon, home.alt_amsl_m + offset[2])
        places = Places(home, vehicle, rally_points, mission)
    return build_report(
        start=start_from_offset(*offset),
        facts=facts,
        airframe=facts.airframe,
        in_fixed_wing=facts.in_fixed_wing,
        vehicle_params=vehicle_params,
        profile_params=None,
        rule_override=rule_override,
        places=places,
    )


# --------------------------------------------------------------------------- profile geometry


def profile_points(plan: Plan) -> list[tuple[float, float]]:
    """(distance from home, altitude above home) corners of the planned flight path.

    Walks the plan's steps: each step ends at its target altitude after its horizontal leg. A
    fixed-wing circles at the loiter radius instead of reaching home.
    """
    d, alt = plan.distance_m, plan.start_alt_m
    points = [(d, alt)]
    for step in plan.steps:
        if step.phase is Phase.LANDED:
            continue
        d = max(0.0, d - step.horizontal_m)
        if step.phase is Phase.RETURN and plan.airframe is Airframe.FW:
            d = plan.params.loiter_radius_m
        alt = step.target_alt_m
        if (d, alt) != points[-1]:
            points.append((d, alt))
    return points


# --------------------------------------------------------------------------- JSON


def _finite_or_none(x: float) -> float | None:
    return round(x, 3) if math.isfinite(x) else None


def _over(plan: Plan, over_home: bool) -> str:
    """Where a step happens: "home", "destination" (a rally point, the mission landing), "start"."""
    if not over_home:
        return "start"
    return "home" if plan.returns_home else "destination"


def plan_to_dict(plan: Plan, choice: RuleChoice) -> dict[str, Any]:
    p = plan.params
    return {
        "rule": plan.rule.value,
        "rule_label": plan.rule.label,
        "rule_source": choice.source,
        "airframe": plan.airframe.value,
        "fixed_wing_return": plan.fixed_wing_return,
        "return_altitude_m": round(plan.return_alt_m, 3),  # above the destination
        "return_altitude_above_home_m": round(plan.return_alt_m + plan.destination_up_m, 3),
        "case": plan.return_altitude.case.name.lower(),
        "explanation": plan.return_altitude.explanation,
        "hold_altitude_m": round(plan.hold_alt_m, 3),
        "ending": plan.ending.value,
        "time_estimate_s": round(plan.time_estimate_s, 1),
        "holds_forever": any(not math.isfinite(s.duration_s) for s in plan.steps),
        "phases": [
            {
                "phase": s.phase.value,
                "over": _over(plan, s.over_home),
                "target_altitude_m": round(s.target_alt_m, 3),
                "horizontal_m": round(s.horizontal_m, 3),
                "duration_s": _finite_or_none(s.duration_s),
            }
            for s in plan.steps
        ],
        "params": {
            "return_alt_m": p.return_alt_m,
            "final_alt_m": p.descend_alt_m,
            "loiter_time_s": p.land_delay_s,
            "wp_radius_m": p.acc_rad_m,
        } if not plan.rule.is_px4 else {
            "RTL_RETURN_ALT": p.return_alt_m,
            "RTL_DESCEND_ALT": p.descend_alt_m,
            "RTL_LAND_DELAY": p.land_delay_s,
            "RTL_MIN_DIST": p.min_dist_m,
            "RTL_CONE_ANG": p.cone_angle_deg,
            "NAV_ACC_RAD": p.acc_rad_m,
            "loiter_radius_m": p.loiter_radius_m,
        },
    }


def destination_to_dict(dest: Destination | None) -> dict[str, Any] | None:
    """`plan.destination` of `plan --json` (README: JSON shapes)."""
    if dest is None:
        return None
    return {
        "kind": dest.kind.value,
        "index": dest.index,
        "label": dest.label,
        "lat_deg": round(dest.point.lat_deg, 8),
        "lon_deg": round(dest.point.lon_deg, 8),
        "alt_amsl_m": round(dest.point.alt_amsl_m, 3),
        "north_m": round(dest.north_m, 3),
        "east_m": round(dest.east_m, 3),
        "up_m": round(dest.up_m, 3),
        "distance_m": round(dest.distance_m, 3),
        "home_distance_m": round(dest.home_distance_m, 3),
        "reason": dest.reason,
        "rtl_type": dest.rtl_type,
        "path": dest.path.value,
        "mission_items": list(dest.mission_items),
        "landing_items": list(dest.landing_items),
        "hazard": dest.hazard,
    }


def report_to_dict(report: PlanReport) -> dict[str, Any]:
    facts = report.facts
    return {
        "offline": report.offline,
        "vehicle": None
        if facts is None
        else {
            "autopilot": facts.autopilot,
            "release": facts.release_text,
            "airframe": facts.airframe.value,
            "in_fixed_wing": facts.in_fixed_wing,
        },
        "start": {
            "distance_m": round(report.start.distance_m, 3),
            "altitude_m": round(report.start.altitude_m, 3),
            "north_m": None if report.start.north_m is None else round(report.start.north_m, 3),
            "east_m": None if report.start.east_m is None else round(report.start.east_m, 3),
        },
        "plan": {
            **plan_to_dict(report.plan, report.rule_choice),
            "destination": destination_to_dict(report.plan.destination),
        },
        "fallback": {
            **plan_to_dict(report.fallback_plan, report.fallback_rule_choice),
            "destination": destination_to_dict(report.fallback_plan.destination),
            "same_as_plan": report.fallback_same,
        },
        "param_sources": dict(sorted(report.params.source.items())),
        "speeds": {
            "climb_m_s": report.speeds.climb_m_s,
            "cruise_m_s": report.speeds.cruise_m_s,
            "descent_m_s": report.speeds.descent_m_s,
            "land_m_s": report.speeds.land_m_s,
            "fw_cruise_m_s": report.speeds.fw_cruise_m_s,
            "fw_climb_m_s": report.speeds.fw_climb_m_s,
            "fw_sink_m_s": report.speeds.fw_sink_m_s,
            "transition_s": report.speeds.transition_s,
        },
        "notes": list(report.notes),
    }
