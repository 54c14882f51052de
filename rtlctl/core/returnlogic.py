"""PX4's Return mode as pure functions: the return altitude, the plan, the phase machine.

This is the one place the rules live. The simulator's Return, `rtlctl plan`, the dashboard's
prediction and the offboard fallback all call it, so a rule is written once and the tests that
guard it use PX4's own numbers (tests/data/return_altitude.csv), not this module's.

The rule changed at PX4 v1.12 and v1.16 (px4-reference.md §1); each release's rule is kept so
that rtlctl predicts what *that* vehicle will do. `Rule.SEED` is the behaviour PX4's user guide
documents, which is what the offboard fallback flies by default.

No I/O, no clocks, no MAVSDK: every input is an argument.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:  # pure data; destination.py imports this module at run time
    from rtlctl.core.destination import Destination

EARTH_RADIUS_M = 6_371_000.0

# Vertical acceptance radii PX4 uses to call an altitude reached (NAV_MC_ALT_RAD, NAV_FW_ALT_RAD).
MC_ALT_ACCEPTANCE_M = 0.8
FW_ALT_ACCEPTANCE_M = 10.0

CONE_ANGLES_DEG = (0, 25, 45, 65, 80, 90)


class Rule(StrEnum):
    """Which return-altitude and phase rules to apply."""

    SEED = "seed"  # PX4's user-guide page (the fallback's default)
    PX4_1_11 = "px4-1.11"  # PX4 up to v1.11
    PX4_1_13 = "px4-1.13"  # v1.12 – v1.13
    PX4_1_15 = "px4-1.15"  # v1.14 – v1.15
    PX4_1_16 = "px4-1.16"  # v1.16 and newer
    ARDUCOPTER_4_6 = "arducopter-4.6"  # ArduCopter 4.6 (rtlctl.core.arducopter_rtl computes it)

    @property
    def label(self) -> str:
        return {
            Rule.SEED: "PX4 user guide (seed page)",
            Rule.PX4_1_11: "PX4 ≤ v1.11",
            Rule.PX4_1_13: "PX4 v1.12–v1.13",
            Rule.PX4_1_15: "PX4 v1.14–v1.15",
            Rule.PX4_1_16: "PX4 ≥ v1.16",
            Rule.ARDUCOPTER_4_6: "ArduCopter 4.6",
        }[self]

    @property
    def is_px4(self) -> bool:
        return self is not Rule.ARDUCOPTER_4_6


# The rules `return_altitude`/`plan_return` below compute; ArduCopter's is in arducopter_rtl.
PX4_RULES: tuple[Rule, ...] = tuple(r for r in Rule if r.is_px4)


class Airframe(StrEnum):
    MC = "mc"
    FW = "fw"
    VTOL = "vtol"


class Phase(StrEnum):
    """Phases of a return, in the order a vehicle passes them (PX4 navigator's RTL states)."""

    IDLE = "IDLE"  # not returning (or landed when Return was asked: PX4 does nothing)
    CLIMB = "CLIMB"
    RETURN = "RETURN"
    TRANSITION = "TRANSITION"  # VTOL back-transition to multicopter
    DESCEND = "DESCEND"
    HOLD = "HOLD"  # hover over home for RTL_LAND_DELAY (forever if -1)
    LAND = "LAND"
    LANDED = "LANDED"
    CIRCLING = "CIRCLING"  # fixed-wing loiter over home


class Ending(StrEnum):
    """How a return ends when nobody interferes."""

    LAND = "land"
    HOLD = "hold"  # multicopter hovers over home forever (RTL_LAND_DELAY = -1)
    CIRCLE = "circle"  # fixed-wing circles home forever (RTL_LAND_DELAY = -1)


class AltitudeCase(StrEnum):
    """Which branch of the rule chose the return altitude (shown to the user by `plan`)."""

    FIXED_WING = "fixed-wing: the higher of the current altitude and RTL_RETURN_ALT"
    NO_CONE = "RTL_CONE_ANG 0 (no cone): the higher of the current altitude and RTL_RETURN_ALT"
    ABOVE_RETURN_ALT = "above RTL_RETURN_ALT: returns at the current altitude"
    CONE_90 = "RTL_CONE_ANG 90: returns at the current altitude"
    WITHIN_MIN_DIST = "within RTL_MIN_DIST of home: RTL_DESCEND_ALT"
    WITHIN_MIN_DIST_CURRENT = "within RTL_MIN_DIST of home, above RTL_DESCEND_ALT: current altitude"
    CONE = "below the cone: climbs to where it meets the cone"
    OUTSIDE_CONE = "outside the cone: climbs to RTL_RETURN_ALT"
    INSIDE_CONE = "inside the cone: returns at the current altitude"
    DESCEND_ALT_FLOOR = "raised to RTL_DESCEND_ALT, the minimum return altitude"
    NEAR_DESTINATION = "within NAV_ACC_RAD of home: twice the distance"
    OUTSIDE_MIN_DIST = "beyond RTL_MIN_DIST: RTL_RETURN_ALT"
    CONE_INSIDE_MIN_DIST = "within RTL_MIN_DIST: the cone's height at this distance"
    ACC_RAD_FLOOR = "raised to twice NAV_ACC_RAD"
    CURRENT_ALTITUDE = "already higher: returns at the current altitude"
    CAPPED_AT_RETURN_ALT = "capped at RTL_RETURN_ALT"
    # ArduCopter (rtlctl.core.arducopter_rtl)
    AP_RTL_ALT = "RTL_ALT: climbs to the return altitude"
    AP_CLIMB_MIN = "RTL_CLIMB_MIN: climbs at least RTL_CLIMB_MIN above the current altitude"
    AP_CONE = "cone: RTL_CONE_SLOPE × the distance from the stopping point to home"
    AP_DESTINATION_ALT = "the rally point's altitude, above RTL_ALT"
    AP_ALT_MIN = "RTL_ALT_MIN: never below 0.3 m"
    AP_FENCE = "capped below the altitude fence (FENCE_ALT_MAX − FENCE_MARGIN)"


@dataclass(frozen=True)
class ReturnParams:
    """The parameters Return reads, in rtlctl's names. Defaults are the seed page's."""

    return_alt_m: float = 60.0  # RTL_RETURN_ALT
    descend_alt_m: float = 30.0  # RTL_DESCEND_ALT
    land_delay_s: float = 0.5  # RTL_LAND_DELAY; -1 = never land
    min_dist_m: float = 10.0  # RTL_MIN_DIST
    cone_angle_deg: int = 45  # RTL_CONE_ANG
    acc_rad_m: float = 10.0  # NAV_ACC_RAD
    loiter_radius_m: float = 80.0  # RTL_LOITER_RAD (v1.12+) or NAV_LOITER_RAD

    # PX4 parameter name → field, in the order `plan` shows them.
    PX4_NAMES: ClassVar[dict[str, str]] = {
        "RTL_RETURN_ALT": "return_alt_m",
        "RTL_DESCEND_ALT": "descend_alt_m",
        "RTL_LAND_DELAY": "land_delay_s",
        "RTL_MIN_DIST": "min_dist_m",
        "RTL_CONE_ANG": "cone_angle_deg",
        "NAV_ACC_RAD": "acc_rad_m",
    }

    @classmethod
    def from_px4(
        cls, values: Mapping[str, float], *, base: ReturnParams | None = None
    ) -> ReturnParams:
        """Build from PX4 parameter names; names missing from `values` keep `base`'s value.

        RTL_LOITER_RAD wins over NAV_LOITER_RAD: PX4 v1.12+ circles at RTL_LOITER_RAD, older
        releases (which lack it) at NAV_LOITER_RAD.
        """
        params = base or cls()
        changes: dict[str, float | int] = {}
        for name, attr in cls.PX4_NAMES.items():
            if name in values:
                v = values[name]
                changes[attr] = round(v) if attr == "cone_angle_deg" else float(v)
        if "RTL_LOITER_RAD" in values:
            changes["loiter_radius_m"] = abs(float(values["RTL_LOITER_RAD"]))
        elif "NAV_LOITER_RAD" in values:
            changes["loiter_radius_m"] = abs(float(values["NAV_LOITER_RAD"]))
        return replace(params, **changes)  # type: ignore[arg-type]

    @classmethod
    def px4_defaults(cls, rule: Rule, airframe: Airframe = Airframe.MC) -> ReturnParams:
        """Defaults of the parameter metadata for a release (not an airframe's boot values)."""
        if rule in (Rule.SEED,):
            return cls()
        old = rule is Rule.PX4_1_11
        return cls(
            return_alt_m=60.0,
            descend_alt_m=30.0,
            land_delay_s=-1.0 if old or airframe is Airframe.FW else 0.0,
            min_dist_m=5.0 if old else 10.0,
            cone_angle_deg=0 if old else 45,
            acc_rad_m=2.0 if airframe is Airframe.MC else 10.0,
            loiter_radius_m=50.0 if old else 80.0,
        )


# Every parameter Return reads, by PX4 name: the one list `plan`, `status`, the fallback and the
# simulator share (the loiter radii feed `loiter_radius_m`, RTL_LOITER_RAD first).
RETURN_PARAM_NAMES: tuple[str, ...] = (*ReturnParams.PX4_NAMES, "RTL_LOITER_RAD", "NAV_LOITER_RAD")


@dataclass(frozen=True)
class AltitudeDecision:
    """A return altitude (metres above the destination) and the branch that chose it."""

    altitude_m: float
    case: AltitudeCase
    rule: Rule

    @property
    def explanation(self) -> str:
        return f"{self.case.value} ({self.rule.label})"


def _cone_tan(cone_angle_deg: float) -> float:
    return math.tan(math.radians(min(max(cone_angle_deg, 1.0), 89.0)))


def _constrain(value: float, low: float, high: float) -> float:
    """PX4's math::constrain: `low` wins when the bounds cross."""
    return low if value < low else (high if value > high else value)


def return_altitude(
    distance_m: float,
    altitude_m: float,
    params: ReturnParams,
    rule: Rule,
    *,
    fixed_wing: bool = False,
) -> AltitudeDecision:
    """The altitude (above the destination) a return started here flies at.

    `distance_m` is horizontal distance to the destination, `altitude_m` the vehicle's altitude
    above it. `fixed_wing` is true for planes and for a VTOL flying in fixed-wing mode.
    """
    if not rule.is_px4:
        raise ValueError(f"{rule.value} is not a PX4 rule: use rtlctl.core.arducopter_rtl")
    ret, des = params.return_alt_m, params.descend_alt_m
    h, d = altitude_m, distance_m
    cone = params.cone_angle_deg

    if fixed_wing:
        if h > ret:
            return AltitudeDecision(h, AltitudeCase.CURRENT_ALTITUDE, rule)
        return AltitudeDecision(ret, AltitudeCase.FIXED_WING, rule)

    if rule in (Rule.SEED, Rule.PX4_1_11):
        if d <= params.min_dist_m:
            if rule is Rule.SEED and h > des:
                return AltitudeDecision(h, AltitudeCase.WITHIN_MIN_DIST_CURRENT, rule)
            return AltitudeDecision(des, AltitudeCase.WITHIN_MIN_DIST, rule)
        if h > ret:
            value, case = h, AltitudeCase.ABOVE_RETURN_ALT
        elif cone >= 90:
            value, case = h, AltitudeCase.CONE_90
        elif cone <= 0:
            value, case = ret, AltitudeCase.NO_CONE
        else:
            cone_height = _constrain(d / _cone_tan(cone), 0.0, ret)
            if h >= cone_height:
                value, case = h, AltitudeCase.INSIDE_CONE
            elif cone_height >= ret:
                value, case = cone_height, AltitudeCase.OUTSIDE_CONE
            else:
                value, case = cone_height, AltitudeCase.CONE
        if value < des:
            return AltitudeDecision(des, AltitudeCase.DESCEND_ALT_FLOOR, rule)
        return AltitudeDecision(value, case, rule)

    # PX4 v1.12 and newer. v1.12–v1.13 apply the cone formula even at RTL_CONE_ANG 0 (clamped
    # to 1°); from v1.14 a zero cone angle means "no cone".
    if cone <= 0 and rule in (Rule.PX4_1_15, Rule.PX4_1_16):
        if h > ret:
            return AltitudeDecision(h, AltitudeCase.CURRENT_ALTITUDE, rule)
        return AltitudeDecision(ret, AltitudeCase.NO_CONE, rule)
    r, case = ret, AltitudeCase.OUTSIDE_MIN_DIST
    if d <= params.acc_rad_m:
        r, case = 2.0 * d, AltitudeCase.NEAR_DESTINATION
    else:
        if d <= params.min_dist_m:
            cone_height = d / _cone_tan(cone)
            if cone_height < r:
                r, case = cone_height, AltitudeCase.CONE_INSIDE_MIN_DIST
        if r < 2.0 * params.acc_rad_m:
            r, case = 2.0 * params.acc_rad_m, AltitudeCase.ACC_RAD_FLOOR
    if rule is Rule.PX4_1_16:
        value = _constrain(r, h, ret)
        if value == h and h != r:
            case = AltitudeCase.CURRENT_ALTITUDE
        elif value == ret and r > ret:
            case = AltitudeCase.CAPPED_AT_RETURN_ALT
        return AltitudeDecision(value, case, rule)
    if h > r:
        return AltitudeDecision(h, AltitudeCase.CURRENT_ALTITUDE, rule)
    return AltitudeDecision(r, case, rule)


# --------------------------------------------------------------------------- releases


def parse_release(release: str) -> tuple[int, int]:
    """'1.16', 'v1.16.0', '1.15.4' → (major, minor). Raises ValueError on anything else."""
    text = release.strip().lstrip("vV")
    parts = text.split(".")
    if len(parts) < 2 or not all(p.isascii() and p.isdigit() for p in parts[:2]):
        raise ValueError(f"not a PX4 release: {release!r} (expected e.g. 1.16)")
    return int(parts[0]), int(parts[1])


def rule_for_release(major: int, minor: int) -> Rule:
    if (major, minor) <= (1, 11):
        return Rule.PX4_1_11
    if (major, minor) <= (1, 13):
        return Rule.PX4_1_13
    if (major, minor) <= (1, 15):
        return Rule.PX4_1_15
    return Rule.PX4_1_16


def release_from_version(flight_sw_version: int) -> tuple[int, int, int] | None:
    """AUTOPILOT_VERSION.flight_sw_version (0xMMmmPPTT) → (major, minor, patch); None if unset."""
    if flight_sw_version <= 0:
        return None
    major = (flight_sw_version >> 24) & 0xFF
    minor = (flight_sw_version >> 16) & 0xFF
    patch = (flight_sw_version >> 8) & 0xFF
    if major == 0 and minor == 0:
        return None
    return major, minor, patch


def rule_for_version(flight_sw_version: int) -> Rule | None:
    """The rule a PX4 of this flight_sw_version flies; None when the version is unknown."""
    release = release_from_version(flight_sw_version)
    return None if release is None else rule_for_release(release[0], release[1])


def version_for_release(major: int, minor: int, patch: int = 0) -> int:
    """(1, 16, 0) → 0x011000FF (FIRMWARE_VERSION_TYPE_OFFICIAL), as PX4 reports it."""
    return (major << 24) | (minor << 16) | (patch << 8) | 0xFF


# --------------------------------------------------------------------------- geometry


def haversine_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Great-circle distance, as PX4's get_distance_to_next_waypoint (R = 6 371 000 m)."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2.0 * EARTH_RADIUS_M * math.atan2(math.sqrt(a), math.sqrt(max(0.0, 1.0 - a)))


def offset_deg(
    lat_deg: float, lon_deg: float, north_m: float, east_m: float
) -> tuple[float, float]:
    """The point `north_m`/`east_m` from (lat, lon), on a local tangent plane (fine below 10 km)."""
    lat = lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat_deg))))
    return lat, lon


def ned_from(
    lat0_deg: float, lon0_deg: float, lat_deg: float, lon_deg: float
) -> tuple[float, float]:
    """(north_m, east_m) of a point relative to an origin; inverse of `offset_deg`."""
    north = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return north, east


# --------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class Speeds:
    """How fast the vehicle climbs, cruises and descends (for the time estimate only)."""

    climb_m_s: float = 3.0
    cruise_m_s: float = 5.0
    descent_m_s: float = 1.3
    land_m_s: float = 0.7
    fw_cruise_m_s: float = 14.0
    fw_climb_m_s: float = 2.5
    fw_sink_m_s: float = 1.7
    transition_s: float = 4.0


@dataclass(frozen=True)
class PlanStep:
    """One phase of the planned return: where, to what altitude, how far, how long."""

    phase: Phase
    over_home: bool  # over the destination; False: over where Return started (CLIMB, hover)
    target_alt_m: float  # above the destination (home unless Plan.destination says otherwise)
    horizontal_m: float
    duration_s: float  # math.inf for a hold that never ends


@dataclass(frozen=True)
class Plan:
    """The return a vehicle will fly from a given start, under a rule."""

    rule: Rule
    airframe: Airframe
    fixed_wing_return: bool  # plane, or VTOL in FW: returns as fixed-wing
    params: ReturnParams
    distance_m: float
    start_alt_m: float
    return_altitude: AltitudeDecision
    hold_alt_m: float  # where it descends to over home: min(RTL_DESCEND_ALT, return altitude)
    ending: Ending
    steps: tuple[PlanStep, ...] = field(default_factory=tuple)
    destination: Destination | None = None  # None: home (every return before rally points)

    @property
    def return_alt_m(self) -> float:
        return self.return_altitude.altitude_m

    @property
    def returns_home(self) -> bool:
        """Return goes home (no destination chosen, or home itself)."""
        return self.destination is None or self.destination.is_home

    @property
    def destination_up_m(self) -> float:
        """The destination's altitude above home: add it to a target to get metres above home."""
        return 0.0 if self.destination is None else self.destination.up_m

    @property
    def phases(self) -> tuple[Phase, ...]:
        return tuple(step.phase for step in self.steps)

    @property
    def time_estimate_s(self) -> float:
        return sum(s.duration_s for s in self.steps if math.isfinite(s.duration_s))

    @property
    def alt_acceptance_m(self) -> float:
        return FW_ALT_ACCEPTANCE_M if self.fixed_wing_return else MC_ALT_ACCEPTANCE_M

    @property
    def arrival_radius_m(self) -> float:
        """Horizontal distance from home at which the return leg is over.

        A fixed-wing return ends where the loiter circle begins (NAV_ACC_RAD + loiter radius);
        a multicopter's at NAV_ACC_RAD.
        """
        lands_on_mission = self.destination is not None and self.destination.path != "direct"
        if self.fixed_wing_return and self.airframe is Airframe.FW and not lands_on_mission:
            return self.params.acc_rad_m + self.params.loiter_radius_m
        return self.params.acc_rad_m

    @property
    def straight_to_land(self) -> bool:
        return _straight_to_land(self.rule, self.fixed_wing_return, self.params.land_delay_s)

    def target_for(self, phase: Phase) -> PlanStep | None:
        for step in self.steps:
            if step.phase is phase:
                return step
        return None


def _straight_to_land(rule: Rule, fixed_wing_return: bool, land_delay_s: float) -> bool:
    """Multicopter with RTL_LAND_DELAY 0 lands from the return altitude (v1.11–1.13, 1.16+);
    v1.14–v1.15 and the seed page stop at RTL_DESCEND_ALT first."""
    return (
        not fixed_wing_return
        and land_delay_s == 0
        and rule in (Rule.PX4_1_11, Rule.PX4_1_13, Rule.PX4_1_16)
    )


def _ending(airframe: Airframe, land_delay_s: float) -> Ending:
    if land_delay_s < 0:
        return Ending.CIRCLE if airframe is Airframe.FW else Ending.HOLD
    return Ending.LAND


def plan_return(
    *,
    distance_m: float,
    altitude_m: float,
    params: ReturnParams,
    rule: Rule,
    airframe: Airframe = Airframe.MC,
    in_fixed_wing: bool | None = None,
    speeds: Speeds | None = None,
    destination: Destination | None = None,
) -> Plan:
    """The phases, targets and time of a return started `distance_m` from its destination at
    `altitude_m` above it (the destination is home unless `destination` names another).

    `in_fixed_wing` says whether a VTOL is flying as a plane (default: planes yes, others no).
    A destination PX4 cannot use gives a hover in place; a mission landing ends in the mission's
    landing sequence (one LAND step), not in the descent over home.
    """
    sp = speeds or Speeds()
    fw_return = airframe is Airframe.FW or (airframe is Airframe.VTOL and bool(in_fixed_wing))
    decision = return_altitude(distance_m, altitude_m, params, rule, fixed_wing=fw_return)
    ret = decision.altitude_m
    hold_alt = min(params.descend_alt_m, ret)
    ending = _ending(airframe, params.land_delay_s)
    steps: list[PlanStep] = []
    accept = FW_ALT_ACCEPTANCE_M if fw_return else MC_ALT_ACCEPTANCE_M
    cruise = sp.fw_cruise_m_s if fw_return else sp.cruise_m_s
    path = "direct" if destination is None else str(destination.path)
    if path == "hover":  # PX4 1.16 hovered in place (px4-reference.md §9)
        hover = (PlanStep(Phase.HOLD, False, altitude_m, 0.0, math.inf),)
        return Plan(
            rule, airframe, fw_return, params, distance_m, altitude_m,
            AltitudeDecision(altitude_m, AltitudeCase.CURRENT_ALTITUDE, rule), altitude_m,
            Ending.HOLD, hover, destination,
        )

    if altitude_m < ret - accept:
        climb_rate = sp.fw_climb_m_s if fw_return else sp.climb_m_s
        climb_s = (ret - altitude_m) / climb_rate
        # A fixed-wing climbs on its way home; a multicopter climbs over where it is.
        climb_h = min(distance_m, climb_s * cruise) if fw_return else 0.0
        steps.append(PlanStep(Phase.CLIMB, False, ret, climb_h, climb_s))
        remaining = distance_m - climb_h
    else:
        remaining = distance_m
    steps.append(PlanStep(Phase.RETURN, True, ret, remaining, remaining / cruise))
    if path != "direct":  # the mission's landing sequence (or the mission path) ends it
        land_s = max(ret, 0.0) / (sp.fw_sink_m_s if fw_return else sp.land_m_s)
        steps.append(PlanStep(Phase.LAND, True, 0.0, 0.0, land_s))
        steps.append(PlanStep(Phase.LANDED, True, 0.0, 0.0, 0.0))
        return Plan(
            rule, airframe, fw_return, params, distance_m, altitude_m, decision, hold_alt,
            Ending.LAND, tuple(steps), destination,
        )

    sink = sp.fw_sink_m_s if fw_return else sp.descent_m_s
    descend_s = max(0.0, ret - hold_alt) / sink
    if airframe is Airframe.FW:
        steps += _fixed_wing_arrival(params, hold_alt, descend_s, sp)
    else:
        steps += _multicopter_arrival(params, rule, fw_return, ret, hold_alt, descend_s, sp)
    return Plan(
        rule, airframe, fw_return, params, distance_m, altitude_m, decision, hold_alt, ending,
        tuple(steps), destination,
    )


def _fixed_wing_arrival(
    params: ReturnParams, hold_alt: float, descend_s: float, sp: Speeds
) -> list[PlanStep]:
    """A plane descends circling home, circles there, and lands only if RTL_LAND_DELAY ≥ 0."""
    circle_s = math.inf if params.land_delay_s < 0 else params.land_delay_s
    steps = [
        PlanStep(Phase.DESCEND, True, hold_alt, 0.0, descend_s),
        PlanStep(Phase.CIRCLING, True, hold_alt, 0.0, circle_s),
    ]
    if params.land_delay_s >= 0:
        steps.append(PlanStep(Phase.LAND, True, 0.0, 0.0, hold_alt / sp.fw_sink_m_s))
        steps.append(PlanStep(Phase.LANDED, True, 0.0, 0.0, 0.0))
    return steps


def _multicopter_arrival(
    params: ReturnParams,
    rule: Rule,
    fw_return: bool,
    ret: float,
    hold_alt: float,
    descend_s: float,
    sp: Speeds,
) -> list[PlanStep]:
    """Over home a multicopter (or a VTOL that flew home as a plane, after its back-transition)
    descends, holds RTL_LAND_DELAY and lands — or, by release, lands straight away."""
    steps: list[PlanStep] = []
    if fw_return:  # VTOL flying as a plane: descends on approach, then back-transitions.
        steps.append(PlanStep(Phase.DESCEND, True, hold_alt, 0.0, descend_s))
        steps.append(PlanStep(Phase.TRANSITION, True, hold_alt, 0.0, sp.transition_s))
        land_from = hold_alt
    elif _straight_to_land(rule, fw_return, params.land_delay_s):
        land_from = ret
    else:
        steps.append(PlanStep(Phase.DESCEND, True, hold_alt, 0.0, descend_s))
        land_from = hold_alt
    needs_hold = params.land_delay_s != 0 or (rule in (Rule.SEED, Rule.PX4_1_15) and not fw_return)
    if needs_hold:
        hold_s = math.inf if params.land_delay_s < 0 else params.land_delay_s
        steps.append(PlanStep(Phase.HOLD, True, land_from, 0.0, hold_s))
    if params.land_delay_s >= 0:
        steps.append(PlanStep(Phase.LAND, True, 0.0, 0.0, land_from / sp.land_m_s))
        steps.append(PlanStep(Phase.LANDED, True, 0.0, 0.0, 0.0))
    return steps


# --------------------------------------------------------------------------- phase machine


@dataclass(frozen=True)
class Progress:
    """What the phase machine needs to know about the vehicle right now."""

    distance_m: float  # horizontal, to the destination (home unless the plan names another)
    altitude_m: float  # above the destination
    time_in_phase_s: float
    landed: bool
    in_fixed_wing: bool = False  # VTOL currently flying as a plane
    transitioning: bool = False  # VTOL transition under way


def first_phase(plan: Plan, altitude_m: float, landed: bool) -> Phase:
    """The phase Return starts in. Landed: PX4 does nothing (IDLE)."""
    if landed:
        return Phase.IDLE
    return plan.steps[0].phase if plan.steps else Phase.RETURN


def _after(plan: Plan, phase: Phase) -> Phase:
    phases = plan.phases
    if phase in phases:
        i = phases.index(phase)
        if i + 1 < len(phases):
            return phases[i + 1]
    return phase


def next_phase(plan: Plan, phase: Phase, progress: Progress) -> Phase:
    """The phase the vehicle should be in, given where it is now. Returns `phase` to stay.

    One transition per call, as PX4's navigator advances one state per iteration; callers loop
    until it returns the same phase if they want to catch up.
    """
    p = progress
    if phase in (Phase.IDLE, Phase.LANDED):
        return phase
    if phase is not Phase.LAND and p.landed:
        return phase  # touched down outside LAND (e.g. a bad estimate): keep PX4's state
    if phase is Phase.CLIMB:
        if p.altitude_m >= plan.return_alt_m - plan.alt_acceptance_m:
            return Phase.RETURN
        return phase
    if phase is Phase.RETURN:
        # PX4 calls the destination reached only when the altitude is reached too (a v1.11
        # vehicle inside RTL_MIN_DIST may still be descending to RTL_DESCEND_ALT).
        at_alt = abs(p.altitude_m - plan.return_alt_m) <= plan.alt_acceptance_m
        near = p.distance_m <= plan.arrival_radius_m or (
            plan.fixed_wing_return
            and plan.airframe is Airframe.VTOL
            and p.distance_m <= plan.params.loiter_radius_m
        )
        return _after(plan, Phase.RETURN) if near and at_alt else phase
    if phase is Phase.DESCEND:
        if p.altitude_m <= plan.hold_alt_m + plan.alt_acceptance_m:
            return _after(plan, Phase.DESCEND)
        return phase
    if phase is Phase.TRANSITION:
        if not p.in_fixed_wing and not p.transitioning:
            return _after(plan, Phase.TRANSITION)
        return phase
    if phase in (Phase.HOLD, Phase.CIRCLING):
        if plan.params.land_delay_s >= 0 and p.time_in_phase_s >= plan.params.land_delay_s:
            return _after(plan, phase)
        return phase
    if phase is Phase.LAND:
        return Phase.LANDED if p.landed else phase
    return phase
