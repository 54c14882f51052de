"""Where the fallback tells the vehicle to be, for a plan, a phase and the latest position.

Pure and cheap on purpose: it runs on every tick of the setpoint stream (>= 10 Hz), so it only
does arithmetic on a `Track` prepared once before the first setpoint. The altitudes come from the
plan's steps (`returnlogic.plan_return`), never from a rule written here.

Why a carrot on the line and not just "home": MAVSDK's global setpoint is a position without a
velocity, and a vehicle sent straight at a far point flies its own path and speed. A point a
fixed lead ahead of the vehicle's projection on the start→home line pulls it along that line, and
the lead (about two seconds of cruise) keeps it at cruise speed without overshooting home, where
the carrot stops. Fixed-wing and VTOL-as-plane returns aim at home itself: a plane circles a
point it reaches, so a carrot a few metres ahead would make it orbit the carrot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtlctl.base.snapshot import GeoPoint
from rtlctl.core.returnlogic import Phase, Plan, haversine_m, ned_from, offset_deg

DEFAULT_LEAD_S = 2.0  # carrot distance in seconds of cruise
MIN_LEAD_M = 3.0
LAND_STEP_S = 1.0  # an offboard touchdown aims this many seconds of landing speed below
TOUCHDOWN_BELOW_M = 1.0  # and finally this far below home, so the vehicle settles on the ground


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A global position setpoint with an AMSL altitude (px4-reference.md §5)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    yaw_deg: float


@dataclass(frozen=True)
class Track:
    """The geometry of one return, computed once: the start→home line and each phase's altitude.

    Local metres are north/east of home on a tangent plane (`returnlogic.ned_from`), which is
    exact enough for the few kilometres a return spans.
    """

    plan: Plan
    home: GeoPoint
    start: GeoPoint
    start_n_m: float
    start_e_m: float
    length_m: float
    dir_n: float  # unit vector start → home
    dir_e: float
    yaw_deg: float  # bearing start → home
    lead_m: float
    land_speed_m_s: float
    phase_alt_m: dict[Phase, float]  # target altitude above home per phase, from the plan

    @classmethod
    def build(
        cls,
        plan: Plan,
        home: GeoPoint,
        start: GeoPoint,
        *,
        cruise_m_s: float,
        land_speed_m_s: float = 0.7,
        lead_s: float = DEFAULT_LEAD_S,
    ) -> Track:
        n, e = ned_from(home.lat_deg, home.lon_deg, start.lat_deg, start.lon_deg)
        length = math.hypot(n, e)
        if length > 1e-6:
            dir_n, dir_e = -n / length, -e / length
            yaw = math.degrees(math.atan2(dir_e, dir_n)) % 360.0
        else:
            dir_n, dir_e, yaw = 0.0, 0.0, 0.0
        alts = {step.phase: step.target_alt_m for step in plan.steps}
        return cls(
            plan=plan,
            home=home,
            start=start,
            start_n_m=n,
            start_e_m=e,
            length_m=length,
            dir_n=dir_n,
            dir_e=dir_e,
            yaw_deg=yaw,
            lead_m=max(MIN_LEAD_M, cruise_m_s * lead_s),
            land_speed_m_s=max(0.1, land_speed_m_s),
            phase_alt_m=alts,
        )

    # -- geometry ---------------------------------------------------------------------------
    def local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        return ned_from(self.home.lat_deg, self.home.lon_deg, lat_deg, lon_deg)

    def along_track_m(self, n_m: float, e_m: float) -> float:
        """How far along start→home the vehicle's projection is, clamped to the line."""
        s = (n_m - self.start_n_m) * self.dir_n + (e_m - self.start_e_m) * self.dir_e
        return 0.0 if s < 0.0 else (self.length_m if s > self.length_m else s)

    def cross_track_m(self, n_m: float, e_m: float) -> float:
        """Signed distance of a point from the start→home line (right of track positive)."""
        dn, de = n_m - self.start_n_m, e_m - self.start_e_m
        return de * self.dir_n - dn * self.dir_e

    def carrot_ne(self, n_m: float, e_m: float) -> tuple[float, float]:
        s = self.along_track_m(n_m, e_m) + self.lead_m
        if s >= self.length_m:
            return 0.0, 0.0
        return self.start_n_m + self.dir_n * s, self.start_e_m + self.dir_e * s

    def altitude_for(self, phase: Phase) -> float:
        """The plan's target altitude for a phase (above home); the return altitude otherwise."""
        return self.phase_alt_m.get(phase, self.plan.return_alt_m)

    def distance_to_home_m(self, position: GeoPoint) -> float:
        return haversine_m(position.lat_deg, position.lon_deg, self.home.lat_deg, self.home.lon_deg)

    # -- setpoints --------------------------------------------------------------------------
    def _at(self, n_m: float, e_m: float, alt_rel_m: float) -> Setpoint:
        lat, lon = offset_deg(self.home.lat_deg, self.home.lon_deg, n_m, e_m)
        return Setpoint(lat, lon, self.home.alt_amsl_m + alt_rel_m, self.yaw_deg)

    def over_home(self, alt_rel_m: float) -> Setpoint:
        """Home at an altitude above it (lining up for the autopilot's Land)."""
        return self._home_at(alt_rel_m)

    def _home_at(self, alt_rel_m: float) -> Setpoint:
        return Setpoint(
            self.home.lat_deg, self.home.lon_deg, self.home.alt_amsl_m + alt_rel_m, self.yaw_deg
        )

    def setpoint(self, phase: Phase, position: GeoPoint) -> Setpoint:
        """The setpoint for `phase` with the vehicle at `position` (AMSL altitude in it)."""
        plan = self.plan
        if phase is Phase.CLIMB:
            alt = self.altitude_for(Phase.CLIMB)
            if plan.fixed_wing_return:
                return self._home_at(alt)  # a plane climbs on its way home
            step = plan.target_for(Phase.CLIMB)
            if step is not None and step.horizontal_m > 0.0:
                n, e = self.carrot_ne(*self.local(position.lat_deg, position.lon_deg))
                return self._at(n, e, alt)
            return Setpoint(
                self.start.lat_deg, self.start.lon_deg, self.home.alt_amsl_m + alt, self.yaw_deg
            )
        if phase is Phase.RETURN:
            alt = self.altitude_for(Phase.RETURN)
            if plan.fixed_wing_return:
                return self._home_at(alt)
            n, e = self.carrot_ne(*self.local(position.lat_deg, position.lon_deg))
            return self._at(n, e, alt)
        if phase is Phase.LAND:
            return self.land_setpoint(position)
        if phase in (Phase.LANDED, Phase.IDLE):
            return self._home_at(-TOUCHDOWN_BELOW_M)
        # DESCEND, TRANSITION, HOLD, CIRCLING: over home at the plan's altitude for the phase.
        return self._home_at(self.altitude_for(phase))

    def land_setpoint(self, position: GeoPoint) -> Setpoint:
        """Controlled offboard descent over home: a target one second of landing speed below."""
        alt_rel = position.alt_amsl_m - self.home.alt_amsl_m
        target = max(-TOUCHDOWN_BELOW_M, alt_rel - self.land_speed_m_s * LAND_STEP_S)
        return self._home_at(target)
