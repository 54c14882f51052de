"""ArduCopter's RTL as pure functions: the return altitude, the plan, the phase machine.

Beside `returnlogic` (PX4's rules), so one vehicle family's rule never leaks into the other's,
yet the result is the same `Plan` of `PlanStep`s, so `plan`, the dashboard, the monitor, the
offboard fallback and `rtlctl sim --autopilot ardupilot` read it without knowing which autopilot
produced it. The rule is ArduCopter 4.6's `ModeRTL::compute_return_target` (mode_rtl.cpp), which
11 SITL returns followed within 0.07 m (ardupilot-reference.md):

    min_alt = max(RTL_ALT_MIN, current + max(0, RTL_CLIMB_MIN))
    target  = max(destination altitude, RTL_ALT, min_alt)
    if RTL_CONE_SLOPE >= 0.5: target = min(target, max(d · RTL_CONE_SLOPE, min_alt))
    target  = min(target, altitude fence − margin)   (when an altitude fence is enabled)
    target  = max(target, current)                   ("ensure we do not descend")

with `d` the horizontal distance from the vehicle's *stopping point* to the destination.
Phases are ArduCopter's RTL submodes: INITIAL_CLIMB → RETURN_HOME → LOITER_AT_HOME (RTL_LOIT_TIME)
→ LAND (RTL_ALT_FINAL 0) or FINAL_DESCENT to RTL_ALT_FINAL, where it then stays for ever — so
the last step of a hovering return is DESCEND, and `Plan.ending` is HOLD.

Parameters here are in SI units (`ArduCopterParams`); `from_ardupilot` converts the vehicle's
centimetres and milliseconds (4.6 names) or metres and seconds (4.7's `_M`/`_S` names).

No I/O, no clocks, no MAVSDK: every input is an argument.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import ClassVar

from rtlctl.base.waypoints import RallyPoint
from rtlctl.core.destination import Candidate, DestinationKind, GeoPoint, metre_metric, pick_closest
from rtlctl.core.returnlogic import (
    MC_ALT_ACCEPTANCE_M,
    Airframe,
    AltitudeCase,
    AltitudeDecision,
    Ending,
    Phase,
    Plan,
    PlanStep,
    Progress,
    ReturnParams,
    Rule,
    Speeds,
    first_phase,
    next_phase,
)

RULE = Rule.ARDUCOPTER_4_6
RTL_ALT_MIN_M = 0.30  # config.h RTL_ALT_MIN (cm 30): the lowest return altitude
MIN_CONE_SLOPE = 0.5  # config.h RTL_MIN_CONE_SLOPE: shallower slopes switch the cone off
FINAL_DESCENT_ACCEPTANCE_M = 0.20  # descent_run: "within 20cm of final altitude"
LAND_DETECT_S = 1.0  # land detector: touchdown held this long, then disarmed
UINT32_MS_MAX = 2**32 - 1  # RTL_LOIT_TIME is compared as uint32 milliseconds

# A negative RTL_LOIT_TIME cast to uint32 is ≈ 49.7 days: for a crew, a loiter that never ends.
FOREVER_S = math.inf


@dataclass(frozen=True)
class ArduCopterParams:
    """What ArduCopter's RTL reads, in SI units. Defaults are ArduCopter 4.6.3's."""

    return_alt_m: float = 15.0  # RTL_ALT (cm); 0 = return at the current altitude
    final_alt_m: float = 0.0  # RTL_ALT_FINAL (cm); ≤ 0 = land and disarm
    climb_min_m: float = 0.0  # RTL_CLIMB_MIN (cm)
    cone_slope: float = 3.0  # RTL_CONE_SLOPE; < 0.5 = no cone
    loiter_time_s: float = 5.0  # RTL_LOIT_TIME (ms); < 0 wraps to ≈ 49.7 days
    speed_m_s: float = 0.0  # RTL_SPEED (cm/s); 0 = WPNAV_SPEED
    alt_type: int = 0  # RTL_ALT_TYPE: 0 above home, 1 terrain (not modelled: relative)
    wp_speed_m_s: float = 10.0  # WPNAV_SPEED (cm/s)
    climb_speed_m_s: float = 2.5  # WPNAV_SPEED_UP (cm/s)
    descent_speed_m_s: float = 1.5  # WPNAV_SPEED_DN (cm/s)
    wp_radius_m: float = 2.0  # WPNAV_RADIUS (cm)
    accel_m_s2: float = 2.5  # WPNAV_ACCEL (cm/s²)
    accel_z_m_s2: float = 1.0  # WPNAV_ACCEL_Z (cm/s²)
    land_speed_m_s: float = 0.5  # LAND_SPEED (cm/s), below LAND_ALT_LOW
    land_speed_high_m_s: float = 0.0  # LAND_SPEED_HIGH (cm/s); 0 = WPNAV_SPEED_DN
    land_alt_low_m: float = 10.0  # LAND_ALT_LOW (cm)
    fence_alt_max_m: float | None = None  # FENCE_ALT_MAX − FENCE_MARGIN, when that fence is on

    # ArduPilot 4.6 name → (field, factor to SI). 4.7 renames them to metres and seconds.
    NAMES_4_6: ClassVar[dict[str, tuple[str, float]]] = {
        "RTL_ALT": ("return_alt_m", 0.01),
        "RTL_ALT_FINAL": ("final_alt_m", 0.01),
        "RTL_CLIMB_MIN": ("climb_min_m", 0.01),
        "RTL_CONE_SLOPE": ("cone_slope", 1.0),
        "RTL_LOIT_TIME": ("loiter_time_s", 0.001),
        "RTL_SPEED": ("speed_m_s", 0.01),
        "RTL_ALT_TYPE": ("alt_type", 1.0),
        "WPNAV_SPEED": ("wp_speed_m_s", 0.01),
        "WPNAV_SPEED_UP": ("climb_speed_m_s", 0.01),
        "WPNAV_SPEED_DN": ("descent_speed_m_s", 0.01),
        "WPNAV_RADIUS": ("wp_radius_m", 0.01),
        "WPNAV_ACCEL": ("accel_m_s2", 0.01),
        "WPNAV_ACCEL_Z": ("accel_z_m_s2", 0.01),
        "LAND_SPEED": ("land_speed_m_s", 0.01),
        "LAND_SPEED_HIGH": ("land_speed_high_m_s", 0.01),
        "LAND_ALT_LOW": ("land_alt_low_m", 0.01),
    }
    NAMES_4_7: ClassVar[dict[str, tuple[str, float]]] = {
        "RTL_ALT_M": ("return_alt_m", 1.0),
        "RTL_ALT_FINAL_M": ("final_alt_m", 1.0),
        "RTL_CLIMB_MIN_M": ("climb_min_m", 1.0),
        "RTL_LOIT_TIME_S": ("loiter_time_s", 1.0),
        "RTL_SPEED_MS": ("speed_m_s", 1.0),
    }

    @classmethod
    def from_ardupilot(
        cls, values: Mapping[str, float], *, base: ArduCopterParams | None = None
    ) -> ArduCopterParams:
        """Build from the vehicle's parameter names and units; missing names keep `base`'s.

        4.7's metre names win over 4.6's centimetre names when a vehicle has both. The fence
        cap applies only when FENCE_ENABLE is on and FENCE_TYPE has the altitude bit (1).
        """
        params = base or cls()
        changes: dict[str, float | int | None] = {}
        for table in (cls.NAMES_4_6, cls.NAMES_4_7):
            for name, (attr, factor) in table.items():
                if name in values:
                    v = float(values[name])
                    changes[attr] = round(v) if attr == "alt_type" else v * factor
        if "FENCE_ENABLE" in values and "FENCE_ALT_MAX" in values:
            on = round(values["FENCE_ENABLE"]) != 0
            alt_bit = round(values.get("FENCE_TYPE", 7)) & 1
            if on and alt_bit:
                changes["fence_alt_max_m"] = float(values["FENCE_ALT_MAX"]) - float(
                    values.get("FENCE_MARGIN", 2.0)
                )
            else:
                changes["fence_alt_max_m"] = None
        return _replace(params, changes)

    # -- derived ---------------------------------------------------------------------------
    @property
    def return_speed_m_s(self) -> float:
        """RTL_SPEED, or WPNAV_SPEED when RTL_SPEED is 0 (mode_rtl: wp_and_spline_init)."""
        return self.speed_m_s if self.speed_m_s > 0 else self.wp_speed_m_s

    @property
    def land_fast_m_s(self) -> float:
        """Landing speed above LAND_ALT_LOW: LAND_SPEED_HIGH, or WPNAV_SPEED_DN when it is 0."""
        return self.land_speed_high_m_s if self.land_speed_high_m_s > 0 else self.descent_speed_m_s

    @property
    def lands(self) -> bool:
        """RTL_ALT_FINAL ≤ 0 lands (build_path: rtl_path.land = rtl_alt_final <= 0)."""
        return self.final_alt_m <= 0

    @property
    def loiter_s(self) -> float:
        """The loiter over home: negative RTL_LOIT_TIME wraps (uint32 ms) to a loiter for ever."""
        return FOREVER_S if self.loiter_time_s < 0 else self.loiter_time_s

    @property
    def cone_on(self) -> bool:
        return self.cone_slope >= MIN_CONE_SLOPE

    def speeds(self) -> Speeds:
        """The same speeds as returnlogic's `Speeds`, for readers that show them or time a
        leg (the plan's step durations already use them)."""
        return Speeds(
            climb_m_s=self.climb_speed_m_s,
            cruise_m_s=self.return_speed_m_s,
            descent_m_s=self.descent_speed_m_s,
            land_m_s=self.land_speed_m_s,
        )

    def as_return_params(self) -> ReturnParams:
        """The PX4-shaped view `Plan.params` carries, for readers that only need the basics
        (the hold's duration, the arrival radius, the altitude it descends to)."""
        loiter = self.loiter_s
        return ReturnParams(
            return_alt_m=self.return_alt_m,
            descend_alt_m=max(0.0, self.final_alt_m),
            land_delay_s=-1.0 if math.isinf(loiter) else loiter,
            min_dist_m=0.0,
            cone_angle_deg=0,
            acc_rad_m=self.wp_radius_m,
            loiter_radius_m=self.wp_radius_m,
        )


def _replace(
    params: ArduCopterParams, changes: Mapping[str, float | int | None]
) -> ArduCopterParams:
    return replace(params, **changes)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the altitude


def target_altitude(
    distance_m: float,
    altitude_m: float,
    params: ArduCopterParams,
    *,
    destination_alt_m: float = 0.0,
) -> AltitudeDecision:
    """The altitude above home ArduCopter 4.6 returns at, and the branch that chose it.

    `distance_m` is the horizontal distance from the vehicle's stopping point (see
    `stopping_point`) to the destination; `altitude_m` the current altitude above home;
    `destination_alt_m` a rally point's altitude above home (home itself: 0).
    """
    h = altitude_m
    floor_alt = h + max(0.0, params.climb_min_m)
    if floor_alt >= RTL_ALT_MIN_M:
        min_alt = floor_alt
        min_case = AltitudeCase.AP_CLIMB_MIN if params.climb_min_m > 0 else (
            AltitudeCase.CURRENT_ALTITUDE
        )
    else:
        min_alt, min_case = RTL_ALT_MIN_M, AltitudeCase.AP_ALT_MIN

    dest = max(destination_alt_m, 0.0)
    ret = params.return_alt_m
    if ret >= dest and ret >= min_alt:
        target, case = ret, AltitudeCase.AP_RTL_ALT
    elif dest >= min_alt:
        target, case = dest, AltitudeCase.AP_DESTINATION_ALT
    else:
        target, case = min_alt, min_case

    if params.cone_on:
        cone = distance_m * params.cone_slope
        if max(cone, min_alt) < target:
            target, case = (cone, AltitudeCase.AP_CONE) if cone > min_alt else (min_alt, min_case)

    fence = params.fence_alt_max_m
    if fence is not None and target > fence:
        target, case = fence, AltitudeCase.AP_FENCE

    if target < h:
        target, case = h, AltitudeCase.CURRENT_ALTITUDE
    return AltitudeDecision(target, case, RULE)


def stopping_point(
    north_m: float, east_m: float, vn_m_s: float, ve_m_s: float, accel_m_s2: float
) -> tuple[float, float]:
    """Where a copter braking at `accel_m_s2` from this velocity comes to rest: the origin of
    ArduCopter's return path (build_path: get_stopping_point), whose distance feeds the cone."""
    v = math.hypot(vn_m_s, ve_m_s)
    if v < 1e-6 or accel_m_s2 <= 0:
        return north_m, east_m
    dist = v * v / (2.0 * accel_m_s2)
    return north_m + vn_m_s / v * dist, east_m + ve_m_s / v * dist


# --------------------------------------------------------------------------- destination


@dataclass(frozen=True)
class Destination:
    """Where ArduCopter's RTL goes (AP_Rally::calc_best_rally_or_home_location) and why."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # above home: a rally point's altitude (home: 0)
    rally_index: int | None  # None: home
    reason: str

    @property
    def kind(self) -> DestinationKind:
        return DestinationKind.HOME if self.rally_index is None else DestinationKind.RALLY


def choose_destination(
    lat_deg: float,
    lon_deg: float,
    home: tuple[float, float, float],
    rally_points: Sequence[RallyPoint] = (),
    *,
    limit_km: float = 0.3,
    include_home: bool = True,
) -> Destination:
    """AP_Rally 4.6: the nearest rally point (any frame: ArduPilot reads them all), unless none
    is within RALLY_LIMIT_KM (when that is > 0) or, with RALLY_INCL_HOME, home is at least as
    close. `home` is (lat, lon, alt AMSL); distances are horizontal, from the vehicle's current
    position. The nearest-candidate step is rtlctl.core.destination's, shared with PX4's rule."""
    hlat, hlon, halt = home
    home_dest = Destination(hlat, hlon, 0.0, None, "home (no rally point)")
    here = GeoPoint(lat_deg, lon_deg, halt)
    candidates = [
        Candidate(DestinationKind.RALLY, i, GeoPoint(p.lat_deg, p.lon_deg, p.alt_amsl_m(halt)))
        for i, p in enumerate(rally_points)
    ]
    best, dist = pick_closest(here, candidates, metre_metric)
    if best is None or best.index is None:
        return home_dest
    if limit_km > 0 and dist > limit_km * 1000.0:
        return replace(
            home_dest, reason=f"home (every rally point beyond RALLY_LIMIT_KM {limit_km:g} km)"
        )
    if include_home and metre_metric(lat_deg, lon_deg, hlat, hlon) <= dist:
        return replace(home_dest, reason="home (closer than the nearest rally point)")
    return Destination(
        best.point.lat_deg, best.point.lon_deg, best.point.alt_amsl_m - halt, best.index,
        f"{best.label} ({dist:.0f} m away)",
    )


# --------------------------------------------------------------------------- the plan


def travel_s(distance_m: float, speed_m_s: float, accel_m_s2: float) -> float:
    """Time to cover a distance from rest to rest with a speed and acceleration limit."""
    d = abs(distance_m)
    if d <= 0:
        return 0.0
    v = max(speed_m_s, 1e-3)
    if accel_m_s2 <= 0:
        return d / v
    if d >= v * v / accel_m_s2:
        return d / v + v / accel_m_s2
    return 2.0 * math.sqrt(d / accel_m_s2)


def landing_s(from_alt_m: float, params: ArduCopterParams) -> float:
    """LAND from an altitude: LAND_SPEED_HIGH above LAND_ALT_LOW, LAND_SPEED below, then the
    land detector's second before the disarm."""
    h = max(0.0, from_alt_m)
    low = max(0.0, params.land_alt_low_m)
    fast_part = max(0.0, h - low)
    slow_part = min(h, low)
    fast = max(params.land_fast_m_s, 0.05)
    slow = max(params.land_speed_m_s, 0.05)
    return fast_part / fast + slow_part / slow + LAND_DETECT_S


def plan_return(
    *,
    distance_m: float,
    altitude_m: float,
    params: ArduCopterParams,
    origin_distance_m: float | None = None,
    destination_alt_m: float = 0.0,
) -> Plan:
    """ArduCopter's return from `distance_m` (horizontal, to the destination) at `altitude_m`.

    `origin_distance_m` is the distance from the stopping point (default: `distance_m`, a
    vehicle at rest). Steps: CLIMB over the stopping point (if it must climb), RETURN at the
    return altitude, HOLD over home for RTL_LOIT_TIME at that altitude, then LAND → LANDED, or
    DESCEND to RTL_ALT_FINAL where it stays (ending HOLD).
    """
    origin = distance_m if origin_distance_m is None else origin_distance_m
    decision = target_altitude(origin, altitude_m, params, destination_alt_m=destination_alt_m)
    ret = decision.altitude_m
    steps: list[PlanStep] = []
    if altitude_m < ret - MC_ALT_ACCEPTANCE_M:
        climb_s = travel_s(ret - altitude_m, params.climb_speed_m_s, params.accel_z_m_s2)
        steps.append(PlanStep(Phase.CLIMB, False, ret, 0.0, climb_s))
    return_s = travel_s(distance_m, params.return_speed_m_s, params.accel_m_s2)
    steps.append(PlanStep(Phase.RETURN, True, ret, distance_m, return_s))
    steps.append(PlanStep(Phase.HOLD, True, ret, 0.0, params.loiter_s))
    if math.isinf(params.loiter_s):
        ending, hold_alt = Ending.HOLD, ret
    elif params.lands:
        steps.append(PlanStep(Phase.LAND, True, 0.0, 0.0, landing_s(ret, params)))
        steps.append(PlanStep(Phase.LANDED, True, 0.0, 0.0, 0.0))
        ending, hold_alt = Ending.LAND, ret
    else:
        final = params.final_alt_m
        rate = params.descent_speed_m_s if final <= ret else params.climb_speed_m_s
        descend_s = travel_s(ret - final, rate, params.accel_z_m_s2)
        steps.append(PlanStep(Phase.DESCEND, True, final, 0.0, descend_s))
        ending, hold_alt = Ending.HOLD, final
    return Plan(
        RULE, Airframe.MC, False, params.as_return_params(), distance_m, altitude_m, decision,
        hold_alt, ending, tuple(steps),
    )


# --------------------------------------------------------------------------- phase machine


# ArduCopter's name for each phase of its RTL (ModeRTL::SubMode, what its logs show).
SUBMODES: dict[Phase, str] = {
    Phase.IDLE: "STARTING",
    Phase.CLIMB: "INITIAL_CLIMB",
    Phase.RETURN: "RETURN_HOME",
    Phase.HOLD: "LOITER_AT_HOME",
    Phase.DESCEND: "FINAL_DESCENT",
    Phase.LAND: "LAND",
    Phase.LANDED: "LAND",
}


def submode_name(phase: Phase) -> str:
    return SUBMODES.get(phase, phase.value)


def first_phase_of(plan: Plan, altitude_m: float, landed: bool) -> Phase:
    """The phase RTL starts in; landed and disarmed, RTL is accepted and nothing moves."""
    return first_phase(plan, altitude_m, landed)


def next_phase_of(plan: Plan, phase: Phase, progress: Progress) -> Phase:
    """ArduCopter's submode advance: `returnlogic.next_phase` walks this plan's steps already
    (CLIMB → RETURN at the return altitude within WPNAV_RADIUS → HOLD for RTL_LOIT_TIME →
    LAND → LANDED, or → DESCEND, the last step, where the vehicle stays)."""
    return next_phase(plan, phase, progress)


def holding_at_end(plan: Plan, phase: Phase, altitude_m: float) -> bool:
    """True once a return that never lands has reached where it stays: hovering at
    RTL_ALT_FINAL (FINAL_DESCENT done) or loitering for ever over home (negative
    RTL_LOIT_TIME). This is the "holds" ending `return --watch` reports as success."""
    if plan.ending is not Ending.HOLD or not plan.steps:
        return False
    last = plan.steps[-1]
    if phase is not last.phase:
        return False
    return abs(altitude_m - last.target_alt_m) <= plan.alt_acceptance_m
