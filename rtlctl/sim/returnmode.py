"""PX4's Return, driven by the pure module: the sim only flies what `returnlogic` decides.

The return altitude and the plan are computed once, at activation, as PX4's navigator does;
each step feeds the vehicle's progress to `next_phase` and flies the phase it names. No rule is
written here: only how to fly each phase and which STATUSTEXT PX4 sends when it starts.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from rtlctl.returnlogic import (
    Airframe,
    Phase,
    Plan,
    Progress,
    ReturnParams,
    Rule,
    first_phase,
    next_phase,
    plan_return,
)
from rtlctl.sim.model import Target, TargetKind, VtolState

if TYPE_CHECKING:
    from rtlctl.sim.autopilot import Autopilot

# PX4 starts a VTOL's back-transition v²/(2·VT_B_DEC_MSS) short of where it lands; the SIH VTOL
# recording (tests/data) began braking about 20 m out at 9.5 m/s.
BACK_TRANSITION_START_DECEL_M_S2 = 2.5


class ReturnDriver:
    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self.phase = Phase.IDLE
        self.plan: Plan | None = None
        self.phase_started_s = 0.0
        self.climb_point = (0.0, 0.0)

    @property
    def active(self) -> bool:
        return self.plan is not None and self.phase is not Phase.IDLE

    # -- activation ------------------------------------------------------------------------
    def activate(self) -> None:
        ap = self.ap
        h = ap.alt_above_home_m()
        d = ap.distance_to_home_m()
        params = ReturnParams.from_px4(ap.params.as_mapping())
        model = ap.model
        in_fw = model.flies_as_plane or model.state.vtol_state is VtolState.TRANSITION_TO_FW
        self.plan = plan_return(
            distance_m=d,
            altitude_m=h,
            params=params,
            rule=ap.cfg.rule,
            airframe=ap.cfg.airframe,
            in_fixed_wing=in_fw,
        )
        n, e, _up = ap.stop_point()
        self.climb_point = (n, e)
        phase = first_phase(self.plan, h, ap.landed)
        if phase is not Phase.IDLE and ap.cfg.rule in (Rule.PX4_1_15, Rule.PX4_1_16):
            ret = self.plan.return_alt_m
            ap.say(
                f"RTL: start return at {round(ap.home_alt_amsl_m() + ret)} m "
                f"({round(ret)} m above destination)"
            )
        self._enter(phase)

    def deactivate(self) -> None:
        if self.phase is not Phase.IDLE:
            self._enter(Phase.IDLE)
        self.plan = None

    # -- stepping --------------------------------------------------------------------------
    def step(self) -> None:
        plan = self.plan
        if plan is None or self.phase in (Phase.IDLE, Phase.LANDED):
            return
        ap = self.ap
        for _ in range(6):  # catch up as PX4 does over several navigator iterations
            progress = Progress(
                distance_m=ap.planar_distance_to_home_m(),
                altitude_m=ap.alt_above_home_m(),
                time_in_phase_s=ap.sim_time - self.phase_started_s,
                landed=ap.landed,
                in_fixed_wing=ap.model.flies_as_plane,
                transitioning=ap.model.transitioning,
            )
            new = next_phase(plan, self.phase, progress)
            if new is self.phase:
                break
            self._enter(new)
        if self.phase is Phase.TRANSITION:
            self._drive_transition()

    def _enter(self, phase: Phase) -> None:
        self.phase = phase
        self.phase_started_s = self.ap.sim_time
        self.ap.log(f"phase {phase.value}")
        self._announce(phase)

    def _announce(self, phase: Phase) -> None:
        plan, ap = self.plan, self.ap
        if plan is None:
            return
        rule = ap.cfg.rule
        newer = rule in (Rule.PX4_1_15, Rule.PX4_1_16)
        where = "destination" if rule is not Rule.PX4_1_11 else "home"
        home_amsl = ap.home_alt_amsl_m()
        forever = plan.params.land_delay_s < 0
        if phase is Phase.LAND:
            ap.say(f"RTL: land at {where}")
        elif phase is Phase.CIRCLING or (phase is Phase.HOLD and forever):
            if forever or not newer:
                ap.say("RTL: completed, loitering")
        elif newer:
            return
        elif phase is Phase.CLIMB:
            ret = plan.return_alt_m
            ap.say(f"RTL: climb to {round(home_amsl + ret)} m ({round(ret)} m above {where})")
        elif phase is Phase.RETURN:
            ret = plan.return_alt_m
            ap.say(f"RTL: return at {round(home_amsl + ret)} m ({round(ret)} m above {where})")
        elif phase is Phase.DESCEND:
            alt = plan.hold_alt_m
            ap.say(f"RTL: descend to {round(home_amsl + alt)} m ({round(alt)} m above {where})")
        elif phase is Phase.HOLD:
            ap.say(f"RTL: loiter {plan.params.land_delay_s:.1f}s")

    # -- flying each phase -----------------------------------------------------------------
    def target(self) -> Target:
        plan, ap = self.plan, self.ap
        if plan is None or self.phase in (Phase.IDLE, Phase.LANDED):
            return Target(TargetKind.IDLE)
        hn, he, hup = ap.home_local()
        radius = math.copysign(max(plan.params.loiter_radius_m, 5.0), ap.loiter_direction())
        phase = self.phase
        if phase is Phase.CLIMB:
            up = hup + plan.return_alt_m
            if plan.fixed_wing_return:
                return Target(TargetKind.POSITION, hn, he, up, loiter_radius_m=radius)
            cn, ce = self.climb_point
            return Target(TargetKind.POSITION, cn, ce, up)
        if phase is Phase.RETURN:
            up = hup + plan.return_alt_m
            if ap.model.flies_as_plane and ap.cfg.vehicle == "vtol":
                return self._straight_home(up)  # crosses the loiter circle instead of joining it
            return Target(TargetKind.POSITION, hn, he, up, loiter_radius_m=radius)
        if phase in (Phase.DESCEND, Phase.CIRCLING):
            up = hup + plan.hold_alt_m
            return Target(TargetKind.POSITION, hn, he, up, loiter_radius_m=radius)
        if phase is Phase.HOLD:
            step = plan.target_for(Phase.HOLD)
            alt = step.target_alt_m if step is not None else plan.hold_alt_m
            return Target(TargetKind.POSITION, hn, he, hup + alt, loiter_radius_m=radius)
        if phase is Phase.TRANSITION:
            return self._transition_target()
        if phase is Phase.LAND:
            return Target(TargetKind.LAND, hn, he, hup, loiter_radius_m=radius)
        return Target(TargetKind.IDLE)

    def _transition_target(self) -> Target:
        plan, ap = self.plan, self.ap
        assert plan is not None
        hn, he, hup = ap.home_local()
        up = hup + plan.hold_alt_m
        if ap.model.flies_as_plane:
            return self._straight_home(up)
        return Target(TargetKind.POSITION, hn, he, up)

    def _straight_home(self, up: float) -> Target:
        """Fixed-wing flight straight at home (VTOL: to back-transition over it)."""
        ap = self.ap
        hn, he, _hup = ap.home_local()
        s = ap.model.state
        dn, de = hn - s.n, he - s.e
        d = math.hypot(dn, de)
        if d < 1e-3:
            return Target(TargetKind.POSITION, hn, he, up)
        v = ap.model.trim_speed()
        climb = 0.25 * (up - s.up)
        return Target(TargetKind.VELOCITY, hn, he, up, v * dn / d, v * de / d, climb)

    def _drive_transition(self) -> None:
        """VTOL: fly at home in FW and back-transition short of it, as PX4 does."""
        ap = self.ap
        model = ap.model
        if not model.flies_as_plane:
            return
        v = model.trim_speed()
        stop_dist = v * v / (2.0 * BACK_TRANSITION_START_DECEL_M_S2)
        s = model.state
        hn, he, _ = ap.home_local()
        heading_err = abs(
            (math.atan2(he - s.e, hn - s.n) - s.yaw + math.pi) % (2 * math.pi) - math.pi
        )
        if ap.planar_distance_to_home_m() <= stop_dist and (
            heading_err < math.radians(30) or ap.planar_distance_to_home_m() < 5.0
        ):
            model.start_transition(to_fw=False)
            ap.log("vtol transition MC")

    @property
    def airframe(self) -> Airframe:
        return self.ap.cfg.airframe
