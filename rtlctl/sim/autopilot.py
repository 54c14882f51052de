"""The simulated PX4's commander and navigator: modes, arming, failsafes, landing, battery, GPS.

It decides *what* the vehicle should do (a `Target` for the flight model) from the mode and
the state; the flight model decides how it moves. Everything here runs in simulated time except
what PX4 ties to the ground station's stream (Offboard entry and loss), which uses wall time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from rtlctl.base.paramcodec import ParamType
from rtlctl.core.returnlogic import RETURN_PARAM_NAMES, Phase, haversine_m, ned_from, offset_deg
from rtlctl.sim.config import SimConfig
from rtlctl.sim.missions import MissionStore
from rtlctl.sim.model import FlightModel, Target, TargetKind, VtolState
from rtlctl.sim.modes import Mode
from rtlctl.sim.offboard import OffboardStream, SetpointKind
from rtlctl.sim.params import ParamStore
from rtlctl.sim.returnmode import ReturnDriver

# MAV_LANDED_STATE
LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
LANDED_TAKEOFF = 3
LANDED_LANDING = 4

# MAV_SEVERITY
SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_NOTICE = 5
SEV_INFO = 6

# COM_OBL_RC_ACT → mode
_OFFBOARD_LOSS_MODES = {
    0: Mode.POSCTL,
    1: Mode.ALTCTL,
    2: Mode.MANUAL,
    3: Mode.RETURN,
    4: Mode.LAND,
    5: Mode.HOLD,
}

# Battery drain in percent per simulated second.
_DRAIN_AIR = {"mc": 100.0 / (20 * 60), "fw": 100.0 / (45 * 60), "vtol": 100.0 / (25 * 60)}
_DRAIN_GROUND_ARMED = 0.005

# PX4's land detector declares "landed" a few seconds after touchdown (2.5–5 s in the recorded
# SIH flights, tests/data); until then the vehicle reports LANDING and stays armed.
LAND_DETECT_S = 4.0

@dataclass
class Gps:
    fix_type: int = 3
    satellites: int = 12
    hdop: float = 0.8

    @property
    def valid(self) -> bool:
        return self.fix_type >= 3


@dataclass
class Home:
    n: float = 0.0
    e: float = 0.0
    up: float = 0.0
    valid: bool = True


class Autopilot:
    land_detect_s = LAND_DETECT_S  # 0: "landed" at touchdown (a personality with its own)
    def __init__(
        self,
        cfg: SimConfig,
        params: ParamStore,
        *,
        log: Callable[[str], None],
        say: Callable[[str, int], None],
    ) -> None:
        self.cfg = cfg
        self.params = params
        self._log = log
        self._say = say
        self.model = FlightModel(cfg.vehicle, params.as_mapping())
        self.sim_time = 0.0
        self.wall = 0.0
        self.lat0, self.lon0, self.alt0 = cfg.home
        self.gps = Gps(0, 0, 99.99) if cfg.no_gps else Gps()
        self.home = Home(valid=not cfg.no_gps)
        self.mode = Mode.HOLD
        self.armed = False
        self.battery_pct = 100.0
        self.offboard = OffboardStream()
        # rally points and mission, stored as the protocol sent (1.18: with a relative flag)
        self.missions = MissionStore(relative_flag=cfg.stores_rally_relative_flag)
        self.offboard_pending_wall: float | None = None
        self.ret = ReturnDriver(self)
        self.failsafe: str | None = None
        self.has_flown = False
        self.landed_at_s: float | None = None
        self.touchdown_s: float | None = None  # when the model touched the ground
        self.touchdown_detected = False
        self.land_available = True  # the `no-land` fault hook clears it
        self.hold_point = (0.0, 0.0, 0.0)
        self.land_point = (0.0, 0.0)
        self.takeoff_point = (0.0, 0.0, 0.0)
        self.speed_override: float | None = None
        self.rc_moved_wall: float | None = None
        self.mode_changes = 0  # counts mode changes (ArduPilot heartbeats each one at once)
        self._low_battery_warned = False
        if cfg.start is not None:
            n, e, up = cfg.start
            if up > 0 and cfg.vehicle == "vtol" and cfg.vtol_mode == "fw":
                self.model.state.vtol_state = VtolState.FW  # placed flying as a plane
            self.model.place(n, e, up, airborne=up > 0)
            if up > 0:
                self.armed = True
                self.has_flown = True
            self.hold_point = (n, e, up)
            if cfg.no_gps:
                self.mode = Mode.ALTCTL

    # -- output ----------------------------------------------------------------------------
    def log(self, line: str) -> None:
        self._log(line)

    def say(self, text: str, severity: int = SEV_INFO) -> None:
        self._say(text, severity)

    # -- geometry --------------------------------------------------------------------------
    def to_global(self, n: float, e: float, up: float) -> tuple[float, float, float]:
        lat, lon = offset_deg(self.lat0, self.lon0, n, e)
        return lat, lon, self.alt0 + up

    def to_local(self, lat: float, lon: float, alt_amsl: float) -> tuple[float, float, float]:
        n, e = ned_from(self.lat0, self.lon0, lat, lon)
        return n, e, alt_amsl - self.alt0

    def global_position(self) -> tuple[float, float, float]:
        s = self.model.state
        return self.to_global(s.n, s.e, s.up)

    def home_local(self) -> tuple[float, float, float]:
        return self.home.n, self.home.e, self.home.up

    def home_global(self) -> tuple[float, float, float]:
        return self.to_global(self.home.n, self.home.e, self.home.up)

    def home_alt_amsl_m(self) -> float:
        return self.alt0 + self.home.up

    def alt_above_home_m(self) -> float:
        return self.model.state.up - self.home.up

    def distance_to_home_m(self) -> float:
        lat, lon, _ = self.global_position()
        hlat, hlon, _ = self.home_global()
        return haversine_m(lat, lon, hlat, hlon)

    def planar_distance_to_home_m(self) -> float:
        s = self.model.state
        return math.hypot(s.n - self.home.n, s.e - self.home.e)

    def loiter_direction(self) -> float:
        return -1.0 if float(self.params.get("NAV_LOITER_RAD")) < 0 else 1.0

    def stop_point(self) -> tuple[float, float, float]:
        """Where a multicopter braking now comes to rest (PX4 holds there, not where it was)."""
        s = self.model.state
        if self.model.flies_as_plane:
            return s.n, s.e, s.up
        v = s.ground_speed
        brake = 0.6 * max(0.5, float(self.params.get("MPC_ACC_HOR")))
        dist = v * v / (2 * brake)
        if v > 1e-3:
            return s.n + s.vn / v * dist, s.e + s.ve / v * dist, s.up
        return s.n, s.e, s.up

    # -- state -----------------------------------------------------------------------------
    @property
    def landed(self) -> bool:
        """On the ground as PX4's land detector says: after a flight, LAND_DETECT_S after
        touchdown (the vehicle sits on the ground, still "landing", meanwhile)."""
        if not self.model.state.on_ground:
            return False
        if self.land_detect_s <= 0:
            return True
        return not (self.armed and self.has_flown) or self.touchdown_detected

    @property
    def position_valid(self) -> bool:
        return not self.cfg.no_gps and self.gps.valid

    @property
    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        if self.mode is Mode.TAKEOFF:
            return LANDED_TAKEOFF
        if self.mode is Mode.LAND or (self.mode is Mode.RETURN and self.ret.phase is Phase.LAND):
            return LANDED_LANDING
        return LANDED_IN_AIR

    @property
    def vtol_state(self) -> int:
        return int(self.model.state.vtol_state)

    # -- modes -----------------------------------------------------------------------------
    @property
    def mode_name(self) -> str:
        """The mode as the sim's log prints it (the autopilot's own name)."""
        return self.mode.px4_name

    def relative_alt_up(self, alt_m: float) -> float:
        """A setpoint's "relative" altitude as local up: PX4 takes it relative to the
        estimator origin (ArduPilot: to home)."""
        return alt_m

    def set_mode(self, mode: Mode, *, by_failsafe: bool = False) -> None:
        """Switch mode (already validated) and set up what the new mode flies."""
        if not by_failsafe:
            self.failsafe = None
        self.offboard_pending_wall = None
        previous = self.mode
        if previous is Mode.RETURN and mode is not Mode.RETURN:
            self.ret.deactivate()
        self.mode = mode
        self.speed_override = None
        if mode is not previous:
            self.mode_changes += 1
            self.log(f"mode {mode.px4_name}")
        n, e, up = self.stop_point()
        if mode in (Mode.HOLD, Mode.POSCTL, Mode.ALTCTL, Mode.MANUAL, Mode.MISSION):
            self.hold_point = (n, e, up)
        elif mode is Mode.LAND:
            self.land_point = (n, e)
        elif mode is Mode.RETURN:
            if previous is Mode.RETURN:
                self.ret.deactivate()
            self.ret.activate()

    def start_takeoff(self, up_local: float) -> None:
        s = self.model.state
        self.takeoff_point = (s.n, s.e, up_local)
        self.set_mode(Mode.TAKEOFF)

    def arm(self) -> None:
        self.armed = True
        self.has_flown = False
        self.landed_at_s = None
        if self.landed and self.position_valid:
            s = self.model.state
            self.home = Home(s.n, s.e, s.up, True)  # PX4 sets home where it arms
        self.log("armed")

    def disarm(self, reason: str | None = None) -> None:
        self.armed = False
        self.has_flown = False
        self.landed_at_s = None
        self.log("disarmed")
        if reason:
            self.say(reason)
        # PX4's navigator modes fall back to Hold once disarmed; Offboard does not: PX4 1.16
        # stays in OFFBOARD, disarmed, after a landing flown by offboard setpoints (issue 9 §6).
        if self.mode in (Mode.RETURN, Mode.LAND, Mode.TAKEOFF):
            self.set_mode(Mode.HOLD, by_failsafe=self.failsafe is not None)

    # -- pilot and faults ------------------------------------------------------------------
    def sticks(self) -> str:
        """The pilot moves the sticks: take over as COM_RC_OVERRIDE allows."""
        self.rc_moved_wall = self.wall
        # PX4 main (1.18) has no COM_RC_OVERRIDE: sticks take over auto modes as with bit 0
        override = int(self.params.get("COM_RC_OVERRIDE")) if "COM_RC_OVERRIDE" in self.params \
            else 1
        if not self.armed or self.landed:
            return "ignored (landed)"
        if self.mode in (Mode.POSCTL, Mode.ALTCTL, Mode.MANUAL):
            return f"ignored (already {self.mode.px4_name})"
        if self.model.flies_as_plane and self.mode is not Mode.OFFBOARD:
            return "ignored (fixed-wing ignores sticks in auto modes)"
        if self.failsafe == "battery":
            return "ignored (critical-battery failsafe)"
        if self.mode is Mode.OFFBOARD:
            if override & 2:
                self.set_mode(Mode.POSCTL)
                self.say("Pilot took over using sticks", SEV_WARNING)
                return "POSCTL"
            return "ignored (COM_RC_OVERRIDE bit1 not set)"
        if self.mode.is_auto:
            if override & 1:
                self.set_mode(Mode.POSCTL)
                self.say("Pilot took over using sticks", SEV_WARNING)
                return "POSCTL"
            return "ignored (COM_RC_OVERRIDE bit0 not set)"
        return "ignored"

    def battery_critical(self) -> str:
        crit = float(self.params.get("BAT_CRIT_THR")) * 100.0
        if self.battery_pct >= crit:
            self.battery_pct = max(0.0, crit - 0.5)
        return self._critical_failsafe()

    def _critical_failsafe(self) -> str:
        self.failsafe = "battery"
        if not self.armed or self.landed:
            self.say("Critical battery level!", SEV_CRITICAL)
            return "no action (landed)"
        action = int(self.params.get("COM_LOW_BAT_ACT"))
        can_return = not self.cfg.no_rtl and self.home.valid and self.position_valid
        if action == 2 or not can_return:
            self.say("Failsafe activated: critical battery, landing", SEV_CRITICAL)
            self.set_mode(Mode.LAND, by_failsafe=True)
            return "AUTO.LAND"
        self.say("Failsafe activated: critical battery, returning", SEV_CRITICAL)
        self.set_mode(Mode.RETURN, by_failsafe=True)
        return "AUTO.RTL"

    def set_battery(self, pct: float) -> None:
        self.battery_pct = max(0.0, min(100.0, pct))
        self._low_battery_warned = self.battery_pct < float(self.params.get("BAT_LOW_THR")) * 100

    # -- offboard --------------------------------------------------------------------------
    def request_offboard(self) -> bool:
        """DO_SET_MODE OFFBOARD: accepted only while setpoints stream; enters once PX4 would."""
        if not self.offboard.streaming(self.wall):
            return False
        if self.mode is Mode.OFFBOARD:
            return True
        if self.offboard.ready(self.wall):
            self.set_mode(Mode.OFFBOARD)
        else:
            self.failsafe = None
            self.offboard_pending_wall = self.wall
        return True

    def _update_offboard(self) -> None:
        wall = self.wall
        if self.offboard_pending_wall is not None:
            if self.offboard.ready(wall):
                self.set_mode(Mode.OFFBOARD)
            elif not self.offboard.streaming(wall) or wall - self.offboard_pending_wall > 3.0:
                self.offboard_pending_wall = None
        if self.mode is Mode.OFFBOARD:
            timeout = float(self.params.get("COM_OF_LOSS_T"))
            if self.offboard.age_s(wall) > max(timeout, 0.0):
                self._offboard_lost()

    def _offboard_lost(self) -> None:
        action = int(self.params.get("COM_OBL_RC_ACT"))
        self.say("Failsafe activated: no offboard signal", SEV_WARNING)
        if action == 6:
            self.log("offboard lost -> TERMINATE")
            self.disarm()
            self.model.target = Target(TargetKind.IDLE)
            return
        if action == 7:
            self.log("offboard lost -> DISARM")
            self.disarm()
            return
        mode = _OFFBOARD_LOSS_MODES.get(action, Mode.POSCTL)
        if mode is Mode.RETURN and (self.cfg.no_rtl or not self.home.valid):
            mode = Mode.LAND
        if mode.needs_position and not self.position_valid:
            mode = Mode.ALTCTL
        self.log(f"offboard lost -> {mode.px4_name}")
        self.set_mode(mode, by_failsafe=True)

    # -- the step --------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        self.sim_time += dt
        self._update_offboard()
        if self.mode is Mode.RETURN:
            self.ret.step()
        self.model.target = self._target()
        self.model.step(dt)
        self._detect_landing()
        if self.mode is Mode.TAKEOFF:
            self._check_takeoff_done()
        self._drain_battery(dt)

    def _target(self) -> Target:
        if not self.armed:
            return Target(TargetKind.IDLE)
        radius = math.copysign(self.model.loiter_radius(), self.loiter_direction())
        mode = self.mode
        if mode is Mode.TAKEOFF:
            n, e, up = self.takeoff_point
            return Target(TargetKind.TAKEOFF, n, e, up, loiter_radius_m=radius)
        if mode is Mode.OFFBOARD:
            return self._offboard_target(radius)
        if self.landed:
            return Target(TargetKind.IDLE)
        if mode is Mode.RETURN:
            if not self.ret.active:
                n, e, up = self.hold_point
                return Target(TargetKind.POSITION, n, e, up, loiter_radius_m=radius)
            return self.ret.target()
        if mode is Mode.LAND:
            n, e = self.land_point
            return Target(TargetKind.LAND, n, e, 0.0, loiter_radius_m=radius)
        n, e, up = self.hold_point
        return Target(
            TargetKind.POSITION, n, e, up, speed_m_s=self.speed_override, loiter_radius_m=radius
        )

    def _offboard_target(self, radius: float) -> Target:
        sp = self.offboard.latest
        if sp is None:
            n, e, up = self.hold_point
            return Target(TargetKind.POSITION, n, e, up, loiter_radius_m=radius)
        if sp.kind is SetpointKind.POSITION:
            return Target(
                TargetKind.POSITION, sp.n, sp.e, sp.up,
                speed_m_s=float(self.params.get("MPC_XY_VEL_MAX")),
                loiter_radius_m=radius, yaw_rad=sp.yaw_rad,
            )
        return Target(
            TargetKind.VELOCITY, vn=sp.vn, ve=sp.ve, vu=sp.vu, yaw_rad=sp.yaw_rad,
            loiter_radius_m=radius,
        )

    def _check_takeoff_done(self) -> None:
        if not self.armed:
            return
        s = self.model.state
        target_up = self.takeoff_point[2]
        tol = 3.0 if self.model.flies_as_plane else 0.3
        if s.up >= target_up - tol and not self.landed:
            self.set_mode(Mode.HOLD)
            n, e, _up = self.hold_point
            self.hold_point = (n, e, target_up)

    def _detect_landing(self) -> None:
        if not self.armed:
            return
        if not self.model.state.on_ground:
            self.has_flown = True
            self.landed_at_s = None
            self.touchdown_s = None
            self.touchdown_detected = False
            return
        if not self.has_flown:
            return
        if self.touchdown_s is None:
            self.touchdown_s = self.sim_time
        if self.sim_time - self.touchdown_s < self.land_detect_s:
            return
        self.touchdown_detected = True
        if self.landed_at_s is None:
            self.landed_at_s = self.sim_time
            self.say("Landing detected")
            return
        delay = float(self.params.get("COM_DISARM_LAND"))
        if delay > 0 and self.sim_time - self.landed_at_s >= delay:
            self.disarm("Disarmed by landing")

    def _drain_battery(self, dt: float) -> None:
        if not self.armed:
            return
        rate = _DRAIN_GROUND_ARMED if self.landed else _DRAIN_AIR[self.cfg.vehicle]
        before = self.battery_pct
        self.battery_pct = max(0.0, self.battery_pct - rate * dt)
        low = float(self.params.get("BAT_LOW_THR")) * 100.0
        crit = float(self.params.get("BAT_CRIT_THR")) * 100.0
        if self.battery_pct < low and not self._low_battery_warned:
            self._low_battery_warned = True
            self.say("Low battery level! Return advised", SEV_WARNING)
        if before >= crit > self.battery_pct and self.failsafe != "battery":
            self._critical_failsafe()

    # -- reports ---------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        s = self.model.state
        lat, lon, alt = self.global_position()
        hn, he, hup = self.home_local()
        plan = self.ret.plan
        return {
            "n": round(s.n - hn, 3),
            "e": round(s.e - he, 3),
            "up": round(s.up - hup, 3),
            "lat": round(lat, 8),
            "lon": round(lon, 8),
            "alt_amsl": round(alt, 3),
            "vn": round(s.vn, 3),
            "ve": round(s.ve, 3),
            "vu": round(s.vu, 3),
            "ground_speed": round(s.ground_speed, 3),
            "distance_to_home": round(self.distance_to_home_m(), 3),
            "mode": self.mode.px4_name,
            "phase": self.ret.phase.value if self.mode is Mode.RETURN else Phase.IDLE.value,
            "armed": self.armed,
            "landed": self.landed,
            "landed_state": self.landed_state,
            "vtol_state": VtolState(self.vtol_state).name,
            "battery": round(self.battery_pct, 2),
            "gps": {"fix": self.gps.fix_type, "sats": self.gps.satellites, "hdop": self.gps.hdop},
            "home": (
                {"lat": round(self.home_global()[0], 8), "lon": round(self.home_global()[1], 8),
                 "alt_amsl": round(self.home_global()[2], 3)}
                if self.home.valid else None
            ),
            "failsafe": self.failsafe,
            "return_altitude": round(plan.return_alt_m, 3) if plan is not None else None,
            "return_case": plan.return_altitude.case.name if plan is not None else None,
            "destination": self.ret.destination_dict(),
            "rule": self.cfg.rule.value,
            "params": {
                name: (
                    int(self.params.get(name))
                    if self.params.ptype(name) is ParamType.INT32
                    else self.params.get(name)
                )
                for name in (
                    *RETURN_PARAM_NAMES, "COM_RC_OVERRIDE", "COM_OF_LOSS_T", "COM_OBL_RC_ACT",
                )
                if name in self.params
            },
            "sim_time": round(self.sim_time, 3),
        }
