"""Kinematic flight model: a point that flies like PX4's controllers, tuned to real PX4 flights.

Not a dynamics simulation: it is the smallest model whose profiles look like PX4's (climb
~3 m/s, multicopter cruise MPC_XY_CRUISE with smooth acceleration, PX4's land-speed profile,
fixed-wing at trim airspeed circling at the loiter radius, VTOL transitions of a few seconds),
because that is what rtlctl's monitor and tests read. All positions are metres in the local
NED origin's frame, with `up` positive.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum

G = 9.81
# The SIH VTOL's back-transition (tests/data/px4-1.16-sih-vtol.csv): it brakes hard, from trim
# airspeed to about a third of it in about a second, then flies on as a multicopter.
BACK_TRANSITION_DECEL_M_S2 = 7.0
BACK_TRANSITION_END_FRACTION = 0.33  # of trim airspeed
# Fixed-wing altitude hold: vertical speed per metre of altitude error. The SIH plane closes the
# last few metres gently (about 0.3 m/s 3–6 m below its target), the SIH VTOL in FW steeply; far
# from the target both climb or sink as fast as they may.
FW_ALT_GAIN = {"fw": 0.07, "vtol": 0.25}
FW_ALT_NEAR_M = 5.0
FW_ALT_FAR_GAIN = 0.25


class VtolState(IntEnum):
    """MAV_VTOL_STATE values."""

    UNDEFINED = 0
    TRANSITION_TO_FW = 1
    TRANSITION_TO_MC = 2
    MC = 3
    FW = 4


class TargetKind(Enum):
    IDLE = "idle"  # on the ground (or cut power): no motion
    POSITION = "position"  # fly to (n, e, up) and hold there (fixed-wing: circle it)
    VELOCITY = "velocity"  # follow (vn, ve, vu)
    LAND = "land"  # descend over (n, e) with PX4's land-speed profile until touchdown
    TAKEOFF = "takeoff"  # climb over (n, e) to `up` at MPC_TKO_SPEED (fixed-wing: climb out)


@dataclass
class Target:
    kind: TargetKind = TargetKind.IDLE
    n: float = 0.0
    e: float = 0.0
    up: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    vu: float = 0.0
    speed_m_s: float | None = None  # horizontal speed cap (None: the mode's default)
    loiter_radius_m: float = 80.0  # fixed-wing circle radius; sign = direction (+ clockwise)
    yaw_rad: float | None = None
    land_fast_m_s: float | None = None  # LAND above the slow-down altitude (None: MPC_Z_V_AUTO_DN)


@dataclass
class VehicleState:
    n: float = 0.0
    e: float = 0.0
    up: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    vu: float = 0.0
    yaw: float = 0.0
    on_ground: bool = True
    vtol_state: VtolState = VtolState.UNDEFINED
    transition_elapsed_s: float = 0.0

    @property
    def ground_speed(self) -> float:
        return math.hypot(self.vn, self.ve)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _toward(value: float, goal: float, max_step: float) -> float:
    if goal > value:
        return min(goal, value + max_step)
    return max(goal, value - max_step)


def _clamp(value: float, low: float, high: float) -> float:
    return max(low, min(high, value))


class FlightModel:
    """Integrates one vehicle; `step(dt)` advances simulated time by `dt` seconds."""

    def __init__(self, vehicle: str, params: Mapping[str, float]) -> None:
        self.vehicle = vehicle
        self.params = params
        self.state = VehicleState()
        if vehicle == "vtol":
            self.state.vtol_state = VtolState.MC
        self.target = Target()
        # `sim --terrain`: the ground under (n, e) above home's altitude (None: flat at home's)
        self.floor: Callable[[float, float], float] | None = None
        self.collided = False  # flew into the ground (not a landing): the autopilot handles it

    # -- queries ---------------------------------------------------------------------------
    @property
    def flies_as_plane(self) -> bool:
        if self.vehicle == "fw":
            return True
        return self.vehicle == "vtol" and self.state.vtol_state is VtolState.FW

    @property
    def transitioning(self) -> bool:
        return self.state.vtol_state in (VtolState.TRANSITION_TO_FW, VtolState.TRANSITION_TO_MC)

    def trim_speed(self) -> float:
        return max(3.0, float(self.params["FW_AIRSPD_TRIM"]))

    def loiter_radius(self) -> float:
        r = float(self.params["NAV_LOITER_RAD"])
        return r if abs(r) >= 5 else 80.0

    # -- commands --------------------------------------------------------------------------
    def start_transition(self, to_fw: bool) -> bool:
        """Begin a VTOL transition; False if not a VTOL or already there."""
        s = self.state
        if self.vehicle != "vtol" or s.on_ground:
            return False
        if to_fw and s.vtol_state in (VtolState.MC, VtolState.TRANSITION_TO_MC):
            s.vtol_state = VtolState.TRANSITION_TO_FW
            s.transition_elapsed_s = 0.0
            if s.ground_speed > 1.0:
                s.yaw = math.atan2(s.ve, s.vn)
            return True
        if not to_fw and s.vtol_state in (VtolState.FW, VtolState.TRANSITION_TO_FW):
            s.vtol_state = VtolState.TRANSITION_TO_MC
            s.transition_elapsed_s = 0.0
            return True
        return False

    def place(self, n: float, e: float, up: float, *, airborne: bool) -> None:
        s = self.state
        s.n, s.e, s.up = n, e, up
        s.vn = s.ve = s.vu = 0.0
        s.on_ground = not airborne
        if airborne and self.flies_as_plane:
            v = self.trim_speed()
            s.vn, s.ve = v * math.cos(s.yaw), v * math.sin(s.yaw)

    # -- integration -----------------------------------------------------------------------
    def step(self, dt: float) -> None:
        s = self.state
        t = self.target
        floor = 0.0 if self.floor is None else self.floor(s.n, s.e)
        if t.kind is TargetKind.IDLE:
            s.vn = s.ve = 0.0
            if s.up > floor:  # power off in the air: it falls
                s.vu -= G * dt
                s.up = max(floor, s.up + s.vu * dt)
            if s.up <= floor:
                s.up, s.vu, s.on_ground = floor, 0.0, True
            return
        if s.vtol_state is VtolState.TRANSITION_TO_FW or s.vtol_state is VtolState.TRANSITION_TO_MC:
            self._step_transition(dt)
        elif self.flies_as_plane:
            self._step_plane(dt)
        else:
            self._step_copter(dt)
        s.n += s.vn * dt
        s.e += s.ve * dt
        s.up += s.vu * dt
        if self.floor is not None:
            floor = self.floor(s.n, s.e)
            self._terrain_contact(floor, t)
        if s.up <= floor:
            s.up = floor
            if s.vu <= 0.0:
                s.vu = 0.0
                if t.kind is TargetKind.LAND or (t.kind is TargetKind.POSITION and t.up <= floor):
                    s.on_ground = True
        elif s.up > floor + 0.05:
            s.on_ground = False

    def _terrain_contact(self, floor: float, t: Target) -> None:
        """Reaching the DEM's ground anywhere but in a landing (or a take-off from it) is a
        collision: the autopilot stops the vehicle as PX4's failure detector would."""
        s = self.state
        if s.up > floor or s.on_ground:
            return
        landing = t.kind in (TargetKind.LAND, TargetKind.TAKEOFF) or (
            t.kind is TargetKind.POSITION and t.up <= floor + 1.0
            and math.hypot(t.n - s.n, t.e - s.e) < 3.0)
        if not landing:
            self.collided = True
            s.vn = s.ve = s.vu = 0.0

    # -- multicopter -----------------------------------------------------------------------
    def _step_copter(self, dt: float) -> None:
        s, t, p = self.state, self.target, self.params
        acc_h = max(0.5, float(p["MPC_ACC_HOR"]))
        if t.kind is TargetKind.VELOCITY:
            vmax = float(p["MPC_XY_VEL_MAX"])
            want_n, want_e = t.vn, t.ve
            sp = math.hypot(want_n, want_e)
            if sp > vmax > 0:
                want_n, want_e = want_n * vmax / sp, want_e * vmax / sp
            want_u = _clamp(t.vu, -float(p["MPC_Z_VEL_MAX_DN"]), float(p["MPC_Z_VEL_MAX_UP"]))
        else:
            dn, de = t.n - s.n, t.e - s.e
            dist = math.hypot(dn, de)
            cap = t.speed_m_s if t.speed_m_s is not None else float(p["MPC_XY_CRUISE"])
            cap = max(0.1, cap)
            brake = 0.6 * acc_h
            speed = min(cap, math.sqrt(2.0 * brake * dist), 1.2 * dist)
            want_n, want_e = (dn / dist * speed, de / dist * speed) if dist > 1e-6 else (0.0, 0.0)
            want_u = self._copter_vertical(s.up, t)
        # horizontal acceleration limit (smooth, like PX4's trajectory generator)
        dvn, dve = want_n - s.vn, want_e - s.ve
        dv = math.hypot(dvn, dve)
        lim = acc_h * dt
        if dv > lim:
            dvn, dve = dvn * lim / dv, dve * lim / dv
        s.vn += dvn
        s.ve += dve
        s.vu = _toward(s.vu, want_u, self._accel_z() * dt)
        if t.yaw_rad is not None:
            s.yaw = t.yaw_rad
        elif s.ground_speed > 1.0:
            s.yaw = math.atan2(s.ve, s.vn)

    def _accel_z(self) -> float:
        """Vertical acceleration limit: PX4's 3 m/s² (MPC_ACC_UP_MAX is not in the PX4 table);
        the ArduCopter personality answers it with WPNAV_ACCEL_Z."""
        return max(0.2, float(self.params.get("MPC_ACC_UP_MAX", 3.0)))

    def _copter_vertical(self, up: float, t: Target) -> float:
        p = self.params
        if t.kind is TargetKind.LAND:
            fast = float(p["MPC_Z_V_AUTO_DN"]) if t.land_fast_m_s is None else t.land_fast_m_s
            slow = float(p["MPC_LAND_SPEED"])
            alt1, alt2 = float(p["MPC_LAND_ALT1"]), float(p["MPC_LAND_ALT2"])
            if up >= alt1:
                rate = fast
            elif up <= alt2 or alt1 <= alt2:
                rate = slow
            else:
                rate = slow + (fast - slow) * (up - alt2) / (alt1 - alt2)
            return -max(0.1, rate)
        up_max = float(p["MPC_TKO_SPEED"] if t.kind is TargetKind.TAKEOFF else p["MPC_Z_V_AUTO_UP"])
        dn_max = float(p["MPC_Z_V_AUTO_DN"])
        dz = t.up - up
        brake_z = min(1.5, 0.8 * self._accel_z())
        mag = min(math.sqrt(2.0 * brake_z * abs(dz)), 1.0 * abs(dz) + 0.05 * (abs(dz) > 0.02))
        return _clamp(math.copysign(mag, dz), -max(0.1, dn_max), max(0.1, up_max))

    # -- fixed-wing ------------------------------------------------------------------------
    def _step_plane(self, dt: float) -> None:
        s, t, p = self.state, self.target, self.params
        v = self.trim_speed()
        if t.kind is TargetKind.VELOCITY and math.hypot(t.vn, t.ve) > 0.5:
            course_goal = math.atan2(t.ve, t.vn)
            ff = 0.0
        else:
            cn, ce = t.n, t.e
            radius = t.loiter_radius_m if abs(t.loiter_radius_m) >= 5 else self.loiter_radius()
            if t.kind is TargetKind.TAKEOFF:
                course_goal, ff = s.yaw, 0.0
            else:
                course_goal, ff = self._orbit_course(cn, ce, radius, v)
        bank = math.radians(_clamp(float(p["FW_R_LIM"]), 15.0, 45.0))
        rate_max = G * math.tan(bank) / v
        err = _wrap(course_goal - s.yaw)
        rate = _clamp(ff + 1.5 * err, -rate_max, rate_max)
        s.yaw = _wrap(s.yaw + rate * dt)
        s.vn, s.ve = v * math.cos(s.yaw), v * math.sin(s.yaw)
        climb_max = min(float(p["FW_T_CLMB_MAX"]), 3.0)
        sink_max = min(float(p["FW_T_SINK_MAX"]), 1.7)
        if t.kind is TargetKind.VELOCITY:
            want_u = _clamp(t.vu, -sink_max, climb_max)
        elif t.kind is TargetKind.LAND:
            want_u = -min(sink_max, 1.5)
        else:
            want_u = _clamp(self._fw_vertical_speed(t.up - s.up), -sink_max, climb_max)
        s.vu = _toward(s.vu, want_u, 1.5 * dt)

    def _fw_vertical_speed(self, error_m: float) -> float:
        near = FW_ALT_GAIN.get(self.vehicle, FW_ALT_FAR_GAIN)
        if abs(error_m) <= FW_ALT_NEAR_M:
            return near * error_m
        beyond = abs(error_m) - FW_ALT_NEAR_M
        return math.copysign(near * FW_ALT_NEAR_M + FW_ALT_FAR_GAIN * beyond, error_m)

    def _orbit_course(self, cn: float, ce: float, radius: float, v: float) -> tuple[float, float]:
        """Vector-field course to a circle of |radius| around (cn, ce); + radius = clockwise."""
        s = self.state
        direction = 1.0 if radius >= 0 else -1.0
        r = abs(radius)
        dn, de = s.n - cn, s.e - ce
        d = math.hypot(dn, de)
        if d < 1e-3:
            return s.yaw, 0.0
        bearing = math.atan2(de, dn)  # from the centre to the vehicle
        course = bearing + direction * (math.pi / 2 + math.atan(2.0 * (d - r) / r))
        ff = direction * v / d if d < 2 * r else 0.0
        return _wrap(course), ff

    # -- VTOL transitions ------------------------------------------------------------------
    def _step_transition(self, dt: float) -> None:
        s, p = self.state, self.params
        s.transition_elapsed_s += dt
        trim = self.trim_speed()
        to_fw = s.vtol_state is VtolState.TRANSITION_TO_FW
        duration = max(0.5, float(p["VT_F_TRANS_DUR"] if to_fw else p["VT_B_TRANS_DUR"]))
        speed = s.ground_speed
        if to_fw:
            speed = min(trim, speed + trim / duration * dt)
        else:
            speed = max(0.0, speed - BACK_TRANSITION_DECEL_M_S2 * dt)
        s.vn, s.ve = speed * math.cos(s.yaw), speed * math.sin(s.yaw)
        s.vu = _toward(s.vu, _clamp(0.5 * (self.target.up - s.up), -1.0, 1.0), 2.0 * dt)
        slow_enough = not to_fw and speed <= BACK_TRANSITION_END_FRACTION * trim
        if s.transition_elapsed_s >= duration or slow_enough:
            s.vtol_state = VtolState.FW if to_fw else VtolState.MC
            if to_fw:
                s.vn, s.ve = trim * math.cos(s.yaw), trim * math.sin(s.yaw)
