"""ArduCopter 4.6.3's flight logic on the shared sim: its modes, arming rules, GUIDED and RTL.

The shared `Autopilot` keeps the geometry, home, GPS, battery and the flight model; this class
replaces what ArduCopter decides differently from PX4 (ardupilot-reference.md): mode numbers and
their entry rules ("Mode change to RTL failed: requires position"), arming refused in RTL, LAND,
BRAKE and AUTO, the mode kept after a disarm, GUIDED flying the last position or velocity target
(velocity targets time out after GUID_TIMEOUT), and RTL flown with `rtlctl.core.arducopter_rtl`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from rtlctl.base.paramcodec import ParamType
from rtlctl.core.arducopter_rtl import (
    ArduCopterParams,
    Destination,
    choose_destination,
    next_phase_of,
    plan_return,
    stopping_point,
    submode_name,
)
from rtlctl.core.returnlogic import Phase, Progress, haversine_m
from rtlctl.sim.ardupilot.modes import CopterMode
from rtlctl.sim.autopilot import (
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    SEV_CRITICAL,
    Autopilot,
)
from rtlctl.sim.config import SimConfig
from rtlctl.sim.model import Target, TargetKind
from rtlctl.sim.offboard import SetpointKind
from rtlctl.sim.params import ParamStore
from rtlctl.sim.returnmode import ReturnDriver


class ArduReturnDriver(ReturnDriver):
    """ArduCopter's RTL: the plan comes from `arducopter_rtl` at activation (build_path), and
    each phase is flown at ArduCopter's speeds. It sends no STATUSTEXT per phase."""

    def __init__(self, ap: Autopilot) -> None:
        super().__init__(ap)
        self.rule_params = ArduCopterParams()
        self.dest = (0.0, 0.0)  # local north, east of the destination (home or a rally point)
        self.destination: Destination | None = None

    def activate(self) -> None:
        ap = self.ap
        params = ArduCopterParams.from_ardupilot(ap.params.snapshot())
        lat, lon, _alt = ap.global_position()
        dest = choose_destination(
            lat, lon, ap.home_global(), ap.missions.rally,
            limit_km=float(ap.params.get("RALLY_LIMIT_KM")),
            include_home=round(float(ap.params.get("RALLY_INCL_HOME"))) != 0,
        )
        dn, de, _ = ap.to_local(dest.lat_deg, dest.lon_deg, ap.alt0)
        s = ap.model.state
        sn, se = stopping_point(s.n, s.e, s.vn, s.ve, params.accel_m_s2)
        self.rule_params = params
        self.plan = plan_return(
            distance_m=haversine_m(lat, lon, dest.lat_deg, dest.lon_deg),
            altitude_m=self._altitude_m(),
            params=params,
            origin_distance_m=math.hypot(sn - dn, se - de),
            destination_alt_m=dest.alt_m,
        )
        self.rule_params, self.dest, self.destination = params, (dn, de), dest
        self.climb_point = (sn, se)
        if dest.rally_index is not None:
            ap.log(f"rtl destination {dest.reason}")
        self._enter(self._first(ap.landed))

    def distance_to_destination_m(self) -> float:
        s = self.ap.model.state
        return math.hypot(s.n - self.dest[0], s.e - self.dest[1])

    def _first(self, landed: bool) -> Phase:
        """On the ground (or disarmed) RTL is accepted and nothing moves."""
        plan = self.plan
        if landed or plan is None or not self.ap.armed:
            return Phase.IDLE
        return plan.steps[0].phase

    def step(self) -> None:
        plan = self.plan
        if plan is None or self.phase in (Phase.IDLE, Phase.LANDED):
            return
        ap = self.ap
        for _ in range(6):
            progress = Progress(
                distance_m=self.distance_to_destination_m(),
                altitude_m=self._altitude_m(),
                time_in_phase_s=ap.sim_time - self.phase_started_s,
                landed=ap.landed,
            )
            new = next_phase_of(plan, self.phase, progress)
            if new is self.phase:
                break
            self._enter(new)

    def _ground_up(self) -> float | None:
        """RTL_ALT_TYPE 1 over `sim --terrain`: the ground under the vehicle, which ArduCopter's
        terrain database (here the DEM) gives; None: altitudes are above home."""
        floor = self.ap.model.floor
        if floor is None or self.rule_params.alt_type != 1:
            return None
        s = self.ap.model.state
        return floor(s.n, s.e)

    def _altitude_m(self) -> float:
        """The altitude RTL measures: above home, or above the terrain (RTL_ALT_TYPE 1)."""
        ground = self._ground_up()
        return self.ap.alt_above_home_m() if ground is None else self.ap.model.state.up - ground

    def _enter(self, phase: Phase) -> None:
        self.phase = phase
        self.phase_started_s = self.ap.sim_time
        self.ap.log(f"phase {phase.value} ({submode_name(phase)})")

    def _announce(self, phase: Phase) -> None:
        """ArduCopter announces nothing per RTL submode."""

    def target(self) -> Target:
        plan, ap = self.plan, self.ap
        if plan is None or self.phase in (Phase.IDLE, Phase.LANDED):
            return Target(TargetKind.IDLE)
        params = self.rule_params
        dn, de = self.dest
        ground = self._ground_up()
        # Altitudes are above home, wherever the destination is (above the terrain under the
        # vehicle with RTL_ALT_TYPE 1, the target following it as it flies).
        home_up = ap.home.up if ground is None else ground
        ret_up = home_up + plan.return_alt_m
        phase = self.phase
        if phase is Phase.CLIMB:
            cn, ce = self.climb_point
            return Target(TargetKind.POSITION, cn, ce, ret_up)
        if phase is Phase.RETURN:
            speed = ap.speed_override or params.return_speed_m_s
            return Target(TargetKind.POSITION, dn, de, ret_up, speed_m_s=speed)
        if phase is Phase.HOLD:
            return Target(TargetKind.POSITION, dn, de, ret_up)
        if phase is Phase.DESCEND:
            return Target(TargetKind.POSITION, dn, de, home_up + plan.hold_alt_m)
        if phase is Phase.LAND:
            return Target(TargetKind.LAND, dn, de, home_up, land_fast_m_s=params.land_fast_m_s)
        return Target(TargetKind.IDLE)


class ArduCopterAutopilot(Autopilot):
    land_detect_s = 0.0  # landed at touchdown; _detect_landing below times the disarm
    crash_text = "Crash: Disarming"  # ArduCopter's crash check

    def __init__(
        self,
        cfg: SimConfig,
        params: ParamStore,
        *,
        log: Callable[[str], None],
        say: Callable[[str, int], None],
    ) -> None:
        super().__init__(cfg, params, log=log, say=say)
        self.ret: ArduReturnDriver = ArduReturnDriver(self)
        airborne = cfg.start is not None and cfg.start[2] > 0
        if airborne:
            self.copter_mode = CopterMode.LOITER if not cfg.no_gps else CopterMode.ALT_HOLD
        else:
            self.copter_mode = CopterMode.STABILIZE
        self.mode = self.copter_mode.behaves_like
        self.guided_since_wall = 0.0
        self.takeoff_active = False

    # -- names -----------------------------------------------------------------------------
    @property
    def mode_name(self) -> str:
        return self.copter_mode.name

    def relative_alt_up(self, alt_m: float) -> float:
        return self.home.up + alt_m

    # -- modes -----------------------------------------------------------------------------
    def mode_refusal(self, want: CopterMode) -> str | None:
        """Why ArduCopter would refuse to enter `want` now (its STATUSTEXT), else None."""
        if want is self.copter_mode:
            return None
        if want is CopterMode.RTL and self.cfg.no_rtl:
            return f"No such mode {int(want)}"  # built without MODE_RTL_ENABLED
        if want.requires_position and not self.position_valid:
            return f"Mode change to {want.name} failed: requires position"
        if want is CopterMode.RTL and not self.home.valid:
            return "Mode change to RTL failed: initialisation failed"
        if want is CopterMode.AUTO:
            return "Mode change to AUTO failed: initialisation failed"  # no mission loaded
        return None

    def set_copter_mode(self, want: CopterMode) -> None:
        """Enter a mode already checked by `mode_refusal`; the same mode again changes nothing
        (Copter::set_mode returns at once, so a second RTL does not restart the return)."""
        previous = self.copter_mode
        if want is previous:
            return
        if previous is CopterMode.RTL:
            self.ret.deactivate()
        self.failsafe = None
        self.takeoff_active = False
        self.speed_override = None
        self.copter_mode = want
        self.mode = want.behaves_like
        self.mode_changes += 1
        self.log(f"mode {want.name}")
        n, e, up = self.stop_point()
        if want is CopterMode.LAND:
            self.land_point = (n, e)
        elif want is CopterMode.RTL:
            self.ret.activate()
        else:
            self.hold_point = (n, e, up)
        if want is CopterMode.GUIDED:
            self.guided_since_wall = self.wall

    def arm_refusal(self) -> str | None:
        if not self.copter_mode.allows_arming:
            return f"Arm: {self.copter_mode.name} mode not armable"
        if self.copter_mode.requires_position and not self.position_valid:
            return "Arm: Need Position Estimate"
        if self.battery_pct < float(self.params.get("BAT_CRIT_THR")) * 100:
            return "Arm: Battery below minimum"
        return None

    def start_takeoff(self, up_local: float) -> None:
        s = self.model.state
        self.takeoff_point = (s.n, s.e, up_local)
        self.takeoff_active = True
        self.log(f"takeoff to {up_local - self.home.up:.1f} m in {self.copter_mode.name}")

    def disarm(self, reason: str | None = None) -> None:
        """ArduCopter keeps its mode when it disarms (an RTL that landed stays in RTL)."""
        self.armed = False
        self.has_flown = False
        self.landed_at_s = None
        self.takeoff_active = False
        self.log("disarmed")
        if reason:
            self.say(reason)

    def sticks(self) -> str:
        self.rc_moved_wall = self.wall
        return f"ignored (ArduCopter keeps {self.copter_mode.name}: change mode to take over)"

    def _critical_failsafe(self) -> str:
        """BATT_FS_CRT_ACT: 0 nothing, 1 LAND, 2–4 RTL (SmartRTL falls back to RTL), 5 disarm."""
        self.failsafe = "battery"
        self.say("Battery 1 is critical", SEV_CRITICAL)
        action = round(float(self.params.get("BATT_FS_CRT_ACT")))
        if not self.armed or self.landed or action == 0:
            return "no action"
        if action == 5:
            self.disarm()
            return "disarmed"
        want = CopterMode.RTL if action in (2, 3, 4) else CopterMode.LAND
        if self.mode_refusal(want) is not None:
            want = CopterMode.LAND
        self.set_copter_mode(want)
        self.failsafe = "battery"
        return want.name

    # -- state -----------------------------------------------------------------------------
    @property
    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        if self.takeoff_active:
            return LANDED_TAKEOFF
        cm = self.copter_mode
        if cm is CopterMode.LAND or (cm is CopterMode.RTL and self.ret.phase is Phase.LAND):
            return LANDED_LANDING
        return LANDED_IN_AIR

    # -- the step --------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        self.sim_time += dt
        if self.copter_mode is CopterMode.RTL and self.armed:
            self.ret.step()
        self.model.target = self._target()
        self.model.step(dt)
        if self.model.collided:
            self._terrain_collision()
        self._detect_landing()
        if self.takeoff_active:
            self._check_takeoff_done()
        self._drain_battery(dt)

    def _target(self) -> Target:
        if not self.armed:
            return Target(TargetKind.IDLE)
        if self.takeoff_active:
            n, e, up = self.takeoff_point
            return Target(TargetKind.TAKEOFF, n, e, up)
        if self.landed:
            return Target(TargetKind.IDLE)
        cm = self.copter_mode
        n, e, up = self.hold_point
        if cm is CopterMode.RTL:
            return self.ret.target() if self.ret.active else Target(TargetKind.POSITION, n, e, up)
        if cm is CopterMode.LAND:
            ln, le = self.land_point
            fast = ArduCopterParams.from_ardupilot(self.params.snapshot()).land_fast_m_s
            return Target(TargetKind.LAND, ln, le, 0.0, land_fast_m_s=fast)
        if cm is CopterMode.GUIDED:
            return self._guided_target()
        return Target(TargetKind.POSITION, n, e, up, speed_m_s=self.speed_override)

    def _guided_target(self) -> Target:
        """The last target sent since GUIDED was entered; a velocity target older than
        GUID_TIMEOUT stops the vehicle where it is."""
        sp = self.offboard.latest
        n, e, up = self.hold_point
        fresh = self.offboard.last_rx_wall is not None and (
            self.offboard.last_rx_wall > self.guided_since_wall
        )
        if sp is None or not fresh:
            return Target(TargetKind.POSITION, n, e, up, speed_m_s=self.speed_override)
        if sp.kind is SetpointKind.POSITION:
            return Target(
                TargetKind.POSITION, sp.n, sp.e, sp.up, speed_m_s=self.speed_override,
                yaw_rad=sp.yaw_rad,
            )
        timeout = max(0.1, float(self.params.get("GUID_TIMEOUT")))
        if self.offboard.age_s(self.wall) > timeout:
            s = self.model.state
            self.hold_point = (s.n, s.e, s.up)
            self.guided_since_wall = self.wall  # hold here until a new target arrives
            return Target(TargetKind.POSITION, s.n, s.e, s.up)
        return Target(TargetKind.VELOCITY, vn=sp.vn, ve=sp.ve, vu=sp.vu, yaw_rad=sp.yaw_rad)

    def _check_takeoff_done(self) -> None:
        s = self.model.state
        target_up = self.takeoff_point[2]
        if self.armed and s.up >= target_up - 0.3 and not self.landed:
            self.takeoff_active = False
            n, e, _up = self.takeoff_point
            self.hold_point = (n, e, target_up)
            self.guided_since_wall = self.wall  # hold the takeoff point until a new target

    def _detect_landing(self) -> None:
        """Landed in LAND or RTL: disarmed after the land detector's second; elsewhere after
        DISARM_DELAY seconds on the ground."""
        if not self.armed:
            return
        if not self.landed:
            self.has_flown = True
            self.landed_at_s = None
            return
        if self.landed_at_s is None:
            self.landed_at_s = self.sim_time
            return
        landing = self.has_flown and self.copter_mode in (CopterMode.LAND, CopterMode.RTL)
        delay = 1.0 if landing else float(self.params.get("DISARM_DELAY"))
        if delay > 0 and self.sim_time - self.landed_at_s >= delay:
            self.disarm()

    def state_dict(self) -> dict[str, object]:
        d = super().state_dict()
        rtl = self.copter_mode is CopterMode.RTL
        d["mode"] = self.copter_mode.name
        d["custom_mode"] = int(self.copter_mode)
        d["phase"] = self.ret.phase.value if rtl else Phase.IDLE.value
        d["submode"] = submode_name(self.ret.phase) if rtl else None
        d["autopilot"] = "ardupilot"
        d["params"] = {
            name: (int(self.params.get(name)) if self.params.ptype(name) is ParamType.INT32
                   else self.params.get(name))
            for name in ("RTL_ALT", "RTL_ALT_FINAL", "RTL_CLIMB_MIN", "RTL_CONE_SLOPE",
                         "RTL_LOIT_TIME", "RTL_SPEED", "RTL_ALT_TYPE", "WPNAV_SPEED",
                         "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED", "LAND_SPEED_HIGH")
        }
        return d

