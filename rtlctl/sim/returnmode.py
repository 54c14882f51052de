"""PX4's Return, driven by the pure module: the sim only flies what `returnlogic` decides.

The destination (home, a rally point, the mission landing: `rtlctl.core.destination`), the return
altitude and the plan are computed once, at activation, as PX4's navigator does; each step feeds
the vehicle's progress towards the destination to `next_phase` and flies the phase it names. No
rule is written here: only how to fly each phase (a mission landing flies its landing sequence;
a destination PX4 cannot use hovers in place, as PX4 1.16 was measured to) and which STATUSTEXT
PX4 sends when it starts.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

from rtlctl.core.destination import (
    LEGACY_QUIRKS,
    Destination,
    GeoPoint,
    ReturnPath,
    choose_destination,
    plan_to_destination,
)
from rtlctl.core.px4_release import px4_quirks
from rtlctl.core.returnlogic import (
    Airframe,
    Phase,
    Plan,
    Progress,
    ReturnParams,
    Rule,
    first_phase,
    next_phase,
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
        self.px4_destination: Destination | None = None
        self.dest_local = (0.0, 0.0, 0.0)  # the destination in the sim's local frame (n, e, up)
        # Waypoints still to fly (local n, e, up): the mission path in RETURN, the landing
        # sequence in LAND; the last one is where it lands.
        self.route: deque[tuple[float, float, float]] = deque()

    @property
    def active(self) -> bool:
        return self.plan is not None and self.phase is not Phase.IDLE

    # -- activation ------------------------------------------------------------------------
    def activate(self) -> None:
        ap = self.ap
        params = ReturnParams.from_px4(ap.params.as_mapping())
        model = ap.model
        in_fw = model.flies_as_plane or model.state.vtol_state is VtolState.TRANSITION_TO_FW
        lat, lon, alt = ap.global_position()
        dest = self._choose(GeoPoint(lat, lon, alt), in_fw)
        self.px4_destination = dest
        self.dest_local = ap.to_local(dest.point.lat_deg, dest.point.lon_deg, dest.point.alt_amsl_m)
        self.plan = plan_to_destination(
            dest,
            alt,
            params=params,
            rule=ap.cfg.rule,
            airframe=ap.cfg.airframe,
            in_fixed_wing=in_fw,
        )
        self.route = deque(self._route(dest))
        ap.log(f"destination {dest.kind.value} {dest.index} path {dest.path.value}: {dest.reason}")
        n, e, _up = ap.stop_point()
        self.climb_point = (n, e)
        phase = first_phase(self.plan, self.plan.start_alt_m, ap.landed)
        if phase is not Phase.IDLE and dest.hovers:
            unsupported = dest.hazard is not None and dest.hazard.startswith("rally")
            ap.say("RTL: unsupported MAV_FRAME" if unsupported else "RTL: no valid mission")
        elif phase is not Phase.IDLE and ap.cfg.rule in (Rule.PX4_1_15, Rule.PX4_1_16):
            ret = self.plan.return_alt_m
            ap.say(
                f"RTL: start return at {round(dest.point.alt_amsl_m + ret)} m "
                f"({round(ret)} m above destination)"
            )
        self._enter(phase)

    def _choose(self, vehicle: GeoPoint, in_fw: bool) -> Destination:
        ap = self.ap
        hlat, hlon, halt = ap.home_global()
        rtl_type = round(float(ap.params.get("RTL_TYPE"))) if "RTL_TYPE" in ap.params else 0
        mission = ap.missions.mission
        return choose_destination(
            rule=ap.cfg.rule,
            rtl_type=rtl_type,
            vehicle=vehicle,
            home=GeoPoint(hlat, hlon, halt),
            rally_points=ap.missions.rally,
            mission=mission if mission.items else None,
            vtol_in_hover=ap.cfg.vehicle == "vtol" and not in_fw,
            quirks=px4_quirks(ap.cfg.release[:2]) if ap.cfg.autopilot == "px4" else LEGACY_QUIRKS,
        )

    def _route(self, dest: Destination) -> list[tuple[float, float, float]]:
        """The waypoints a mission landing or a mission-path return flies, in the local frame."""
        ap = self.ap
        items = ap.missions.mission.items
        home_alt = ap.home_alt_amsl_m()
        seq = dest.landing_items if dest.path is ReturnPath.MISSION_LANDING else dest.mission_items
        points = [
            ap.to_local(items[i].lat_deg, items[i].lon_deg, items[i].alt_amsl_m(home_alt))
            for i in seq
            if i < len(items)
        ]
        if dest.path is ReturnPath.MISSION_REVERSE:
            points.append(ap.home_local())
        return points

    def destination_dict(self) -> dict[str, object] | None:
        """Where this Return is going, for the control port's `state` (tests read it)."""
        dest = self.px4_destination
        if dest is None:
            return None
        return {
            "kind": dest.kind.value, "index": dest.index, "path": dest.path.value,
            "north_m": round(dest.north_m, 3), "east_m": round(dest.east_m, 3),
            "up_m": round(dest.up_m, 3), "reason": dest.reason, "hazard": dest.hazard,
        }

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
        if self._follow_route():
            return
        for _ in range(6):  # catch up as PX4 does over several navigator iterations
            progress = Progress(
                distance_m=self._distance_to_return_point(),
                altitude_m=ap.model.state.up - self._ref_up(),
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

    def _ref_up(self) -> float:
        """The local altitude the plan's targets are measured from (the destination's)."""
        plan = self.plan
        return self.ap.home.up + (plan.destination_up_m if plan is not None else 0.0)

    def _return_point(self) -> tuple[float, float]:
        """Where the RETURN leg heads: the destination, or a mission landing's first waypoint."""
        dest = self.px4_destination
        if dest is not None and dest.path is ReturnPath.MISSION_LANDING and self.route:
            n, e, _ = self.route[0]
            return n, e
        return self.dest_local[0], self.dest_local[1]

    def _distance_to_return_point(self) -> float:
        s = self.ap.model.state
        n, e = self._return_point()
        return math.hypot(s.n - n, s.e - e)

    def _follow_route(self) -> bool:
        """Mission-path returns (RTL_TYPE 2/4): fly the waypoints, land at the last. True while
        the route, not the phase machine, decides."""
        dest, ap = self.px4_destination, self.ap
        if dest is None or not dest.follows_mission:
            landing = dest is not None and dest.path is ReturnPath.MISSION_LANDING
            if landing and self.phase is Phase.LAND:
                self._pop_reached()
            return False
        if self.phase is Phase.RETURN:
            self._pop_reached()
            if len(self.route) <= 1:
                self._enter(Phase.LAND)
            return True
        if self.phase is Phase.LAND and ap.landed:
            self._enter(Phase.LANDED)
        return self.phase in (Phase.LAND, Phase.LANDED)

    def _pop_reached(self) -> None:
        plan, s = self.plan, self.ap.model.state
        if plan is None:
            return
        accept = max(plan.params.acc_rad_m, 15.0 if self.ap.model.flies_as_plane else 1.0)
        while len(self.route) > 1:
            n, e, _up = self.route[0]
            if math.hypot(s.n - n, s.e - e) > accept:
                break
            self.route.popleft()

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
        home_amsl = ap.home_alt_amsl_m() + plan.destination_up_m  # the destination AMSL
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
        hn, he, _dup = self.dest_local
        hup = self._ref_up()
        radius = math.copysign(max(plan.params.loiter_radius_m, 5.0), ap.loiter_direction())
        phase = self.phase
        if self.px4_destination is not None and self.px4_destination.hovers:
            cn, ce = self.climb_point
            return Target(
                TargetKind.POSITION, cn, ce, hup + plan.return_alt_m, loiter_radius_m=radius
            )
        routed = self._route_target(radius)
        if routed is not None:
            return routed
        if phase is Phase.CLIMB:
            up = hup + plan.return_alt_m
            if plan.fixed_wing_return:
                return Target(TargetKind.POSITION, hn, he, up, loiter_radius_m=radius)
            cn, ce = self.climb_point
            return Target(TargetKind.POSITION, cn, ce, up)
        if phase is Phase.RETURN:
            up = hup + plan.return_alt_m
            rn, re_ = self._return_point()
            if ap.model.flies_as_plane and (ap.cfg.vehicle == "vtol" or (rn, re_) != (hn, he)):
                return self._straight_to(rn, re_, up)  # crosses the circle instead of joining it
            return Target(TargetKind.POSITION, rn, re_, up, loiter_radius_m=radius)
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

    def _route_target(self, radius: float) -> Target | None:
        """The waypoint a mission path or a mission landing flies to now (None: not routed)."""
        dest, plan, ap = self.px4_destination, self.plan, self.ap
        if dest is None or plan is None or not self.route:
            return None
        routed = dest.follows_mission and self.phase in (Phase.RETURN, Phase.LAND)
        landing = dest.path is ReturnPath.MISSION_LANDING and self.phase is Phase.LAND
        if not (routed or landing):
            return None
        n, e, up = self.route[0]
        if self.phase is Phase.LAND and len(self.route) == 1:
            return Target(TargetKind.LAND, n, e, ap.home.up, loiter_radius_m=radius)
        if ap.model.flies_as_plane:
            return self._straight_to(n, e, up)
        return Target(TargetKind.POSITION, n, e, up, loiter_radius_m=radius)

    def _transition_target(self) -> Target:
        plan = self.plan
        assert plan is not None
        hn, he, _ = self.dest_local
        up = self._ref_up() + plan.hold_alt_m
        if self.ap.model.flies_as_plane:
            return self._straight_to(hn, he, up)
        return Target(TargetKind.POSITION, hn, he, up)

    def _straight_to(self, hn: float, he: float, up: float) -> Target:
        """Fixed-wing flight straight at a point (VTOL: to back-transition over it)."""
        ap = self.ap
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
        hn, he, _ = self.dest_local
        heading_err = abs(
            (math.atan2(he - s.e, hn - s.n) - s.yaw + math.pi) % (2 * math.pi) - math.pi
        )
        dist = math.hypot(s.n - hn, s.e - he)
        if dist <= stop_dist and (heading_err < math.radians(30) or dist < 5.0):
            model.start_transition(to_fw=False)
            ap.log("vtol transition MC")

    @property
    def airframe(self) -> Airframe:
        return self.ap.cfg.airframe
