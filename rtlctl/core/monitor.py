"""Pure: a stream of snapshots and a plan → where the return is, whether it conforms, how it ends.

PX4 does not report its navigator's RTL state, so for a native Return the phase is inferred from
telemetry with returnlogic's phase machine (`next_phase`) — the same machine the simulator flies
and the fallback follows — fed with what the vehicle shows. When rtlctl itself flies (the offboard
fallback) the phase comes from the fallback and is not inferred.

No clocks and no I/O: time is each snapshot's `time_s`, so a recorded flight replays exactly and
every ending can be unit-tested by feeding made-up snapshots.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum

from rtlctl.base.errors import ExitCode
from rtlctl.base.plaindata import quick_init
from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, Snapshot, VtolState
from rtlctl.core.groundwatch import GroundWatch
from rtlctl.core.returnlogic import (
    Airframe,
    Ending,
    Phase,
    Plan,
    Progress,
    first_phase,
    haversine_m,
    ned_from,
    next_phase,
)

# A heartbeat older than this means the link is down (MAVSDK itself gives up after 3 s).
LINK_LOST_AFTER_S = 3.0
# Cruise off the planned return altitude by more than this is a conformance warning.
CRUISE_TOLERANCE_MC_M = 3.0
CRUISE_TOLERANCE_FW_M = 10.0  # PX4's own fixed-wing altitude acceptance (NAV_FW_ALT_RAD)
# Sinking faster than this before home counts as "descending before home".
DESCENT_WARN_MC_M_S = 0.7
DESCENT_WARN_FW_M_S = 2.0
# A condition must hold this long (ground seconds) before it becomes a warning: one noisy sample
# must not raise one; a plane needs time to turn around when Return starts facing away.
WARN_AFTER_MC_S = 1.5
WARN_AFTER_FW_S = 25.0
# Touchdown farther than NAV_ACC_RAD + this from home is not "landed at home".
LANDING_MARGIN_M = 5.0
PILOT_MODES = frozenset({FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL})
TEXTS_KEPT = 50
PROFILE_POINTS_MAX = 600


class Warn(StrEnum):
    OFF_ALTITUDE = "off-altitude"
    DESCENDING_EARLY = "descending-before-home"
    HEADING_AWAY = "heading-away"
    HEADING_HOME = "heading-home-not-destination"  # PX4 1.16 sometimes ignores its rally point
    TERRAIN = "terrain-clearance"  # --terrain: closer to the DEM's ground than the margin

# Velocity within this of the bearing to home (and off the destination's) is "heading home".
HEADING_HOME_CONE_DEG = 25.0


@dataclass(frozen=True)
class Outcome:
    """How watching ended: the exit code and one line saying what happened and what to do."""

    code: ExitCode
    reason: str


@dataclass(frozen=True)
class MonitorConfig:
    plan: Plan
    home: GeoPoint  # the destination Return flies to (home, a rally point, the mission landing)
    real_home: GeoPoint | None = None  # home, when the destination is somewhere else
    link_timeout_s: float = 10.0  # link lost longer than this → exit 7
    deadline_s: float | None = None  # ground seconds from the start; past it → exit 8
    fallback: bool = False  # rtlctl flies (phase from the fallback, no mode judgement)
    attached: bool = False  # `rtlctl watch`: the plan was made mid-flight, not at the start
    terrain: GroundWatch | None = None  # --terrain: warn when the clearance drops below margin

    @property
    def cruise_tolerance_m(self) -> float:
        return CRUISE_TOLERANCE_FW_M if self.plan.fixed_wing_return else CRUISE_TOLERANCE_MC_M

    @property
    def landing_radius_m(self) -> float:
        return self.plan.params.acc_rad_m + LANDING_MARGIN_M

    @property
    def elsewhere(self) -> bool:
        """The destination is not home (a rally point or the mission landing)."""
        return self.real_home is not None and not self.plan.returns_home

    @property
    def where(self) -> str:
        """What the messages call the destination: "home", "rally point 2"."""
        return self.plan.destination.label if self.elsewhere and self.plan.destination else "home"


@quick_init
@dataclass(frozen=True)
class MonitorState:
    """Everything the dashboard shows, as plain numbers (rendering lives in dashboard.py)."""

    elapsed_s: float
    snapshot: Snapshot
    phase: Phase
    phase_elapsed_s: float
    phase_changed: bool  # this update entered a new phase
    distance_m: float | None  # horizontal, to home
    altitude_m: float | None  # above home
    target_alt_m: float  # the current phase's target altitude
    ground_speed_m_s: float | None
    climb_m_s: float | None  # vertical speed, positive up
    eta_home_s: float | None  # time until over home (0 once there)
    progress: float  # 0..1 of the horizontal way home
    link_lost: bool
    link_age_s: float | None
    warnings: tuple[tuple[Warn, str], ...]  # active conformance warnings (kind, text)
    texts: tuple[tuple[float, str], ...]  # the last TEXTS_KEPT (elapsed_s, text), oldest first
    texts_total: int  # texts received so far (a reader prints those it has not seen)
    profile: tuple[tuple[float, float], ...]  # (distance_m, altitude_m) flown so far
    outcome: Outcome | None
    fallback: bool


@dataclass(frozen=True)
class Summary:
    """The final report: what was flown against what was planned."""

    duration_s: float
    peak_alt_m: float | None
    cruise_alt_m: float | None  # median altitude during RETURN
    planned_return_alt_m: float
    landing_distance_m: float | None  # horizontal distance from the destination at touchdown
    path_length_m: float
    final_phase: Phase
    outcome: Outcome
    warnings_seen: tuple[str, ...]
    fallback: bool
    destination: str = "home"  # "rally point 2", "the mission landing"
    landing_home_distance_m: float | None = None  # from home, when the destination is elsewhere


def distance_to(home: GeoPoint, pos: GeoPoint) -> float:
    return haversine_m(pos.lat_deg, pos.lon_deg, home.lat_deg, home.lon_deg)


def is_landed(snap: Snapshot) -> bool:
    """On the ground by any sign PX4 gives: landed state, in-air flag, or disarmed."""
    if snap.on_ground:
        return True
    if not snap.armed and snap.flight_mode is not FlightMode.UNKNOWN:
        return True
    return snap.landed_state is not LandedState.UNKNOWN and not snap.in_air


def progress_of(
    snap: Snapshot, home: GeoPoint, time_in_phase_s: float, dest_up_m: float = 0.0
) -> Progress | None:
    """The phase machine's inputs from a snapshot; None until position and altitude are known.

    `home` is the destination; `dest_up_m` its height above home (the plan's altitudes are above
    the destination, the vehicle reports its altitude above home)."""
    if snap.position is None or snap.alt_rel_m is None:
        return None
    return Progress(
        distance_m=distance_to(home, snap.position),
        altitude_m=snap.alt_rel_m - dest_up_m,
        time_in_phase_s=time_in_phase_s,
        landed=is_landed(snap),
        in_fixed_wing=snap.vtol_state is VtolState.FW,
        transitioning=snap.vtol_state in (VtolState.TRANSITION_TO_FW, VtolState.TRANSITION_TO_MC),
    )


@dataclass
class _Timer:
    """How long a condition has held (ground seconds); resets when it stops holding."""

    since_s: float | None = None

    def held_for(self, condition: bool, now_s: float) -> float:
        if not condition:
            self.since_s = None
            return 0.0
        if self.since_s is None:
            self.since_s = now_s
        return now_s - self.since_s


@dataclass
class _Track:
    """The flown profile, decimated so a long flight keeps a bounded number of points."""

    points: list[tuple[float, float]] = field(default_factory=list)
    step_m: float = 1.0
    frozen: tuple[tuple[float, float], ...] = ()

    def add(self, distance_m: float, altitude_m: float) -> None:
        if self.points:
            d0, a0 = self.points[-1]
            if abs(distance_m - d0) < self.step_m and abs(altitude_m - a0) < self.step_m:
                return
        self.points.append((distance_m, altitude_m))
        if len(self.points) > PROFILE_POINTS_MAX:
            self.points = self.points[::2]
            self.step_m *= 2
        self.frozen = tuple(self.points)


class Monitor:
    """Feeds snapshots through the phase machine and watches for the endings.

    `start_s` is the ground time Return was confirmed (or watching began).
    """

    def __init__(self, config: MonitorConfig, start_s: float) -> None:
        self.config = config
        self.plan = config.plan
        self.start_s = start_s
        self.phase = Phase.IDLE
        self.phase_since_s = start_s
        self._started = False
        self._texts: deque[tuple[float, str]] = deque(maxlen=TEXTS_KEPT)
        self._texts_frozen: tuple[tuple[float, str], ...] | None = ()
        self._ne: tuple[float, float] | None = None  # this sample's (north, east) from home
        self._texts_total = 0
        self._track = _Track()
        self._cruise: list[float] = []
        self._peak: float | None = None
        self._path_m = 0.0
        self._last_ne: tuple[float, float] | None = None
        self._last_distance: float | None = None
        self._landing_distance: float | None = None
        self._landing_home_distance: float | None = None
        self._warn_timers = {w: _Timer() for w in Warn}
        self._warnings: dict[Warn, str] = {}
        self._seen: dict[Warn, str] = {}
        self._outcome: Outcome | None = None
        self._last: MonitorState | None = None
        self._now_s = start_s

    # -- inputs ------------------------------------------------------------------------------
    def add_text(self, text: str, time_s: float) -> None:
        """A STATUSTEXT from the vehicle, or an event of rtlctl's own (the fallback's)."""
        self._texts.append((time_s - self.start_s, text))
        self._texts_total += 1
        self._texts_frozen = None

    def end(self, outcome: Outcome) -> None:
        """An ending decided outside the monitor (Ctrl-C, the fallback's own ending)."""
        if self._outcome is None:
            self._outcome = outcome

    @property
    def outcome(self) -> Outcome | None:
        return self._outcome

    def update(self, snap: Snapshot, *, external_phase: Phase | None = None) -> MonitorState:
        now = snap.time_s
        self._now_s = now
        cfg = self.config
        link_age = snap.heartbeat_age_s
        link_lost = (not snap.connected) or (link_age is not None and link_age > LINK_LOST_AFTER_S)
        previous_phase = self.phase

        prog = progress_of(snap, cfg.home, now - self.phase_since_s, self.plan.destination_up_m)
        pos = snap.position
        self._ne = (
            None
            if pos is None
            else ned_from(cfg.home.lat_deg, cfg.home.lon_deg, pos.lat_deg, pos.lon_deg)
        )
        if self._outcome is None:
            if link_lost:
                age = link_age if link_age is not None else now - self.start_s
                if age > cfg.link_timeout_s and not cfg.fallback:
                    self._outcome = Outcome(
                        ExitCode.LINK_LOST,
                        f"link lost for {age:.0f} s (more than --timeout {cfg.link_timeout_s:g} s);"
                        " the vehicle continues on its own under its data-link-loss failsafe — "
                        "restore the link and run `rtlctl watch` to follow it",
                    )
            elif prog is not None:
                # Stale telemetry during a link loss says nothing: only judge live samples.
                self._advance(snap, prog, external_phase)
                self._collect(snap, prog)
                self._conform(snap, prog)
                if self._outcome is None:
                    self._judge(snap, prog)
            if (
                self._outcome is None
                and cfg.deadline_s is not None
                and now - self.start_s > cfg.deadline_s
            ):
                self._outcome = Outcome(
                    ExitCode.TIMEOUT,
                    f"the return has not ended after {now - self.start_s:.0f} s (phase "
                    f"{self.phase.value}); the vehicle continues — check it, or watch again "
                    "with `rtlctl watch`",
                )

        state = self._state(snap, prog, link_lost, self.phase is not previous_phase)
        self._last = state
        return state

    # -- phase --------------------------------------------------------------------------------
    def _advance(self, snap: Snapshot, prog: Progress, external: Phase | None) -> None:
        now = snap.time_s
        if external is not None:
            if external is not self.phase:
                self._enter(external, now)
            self._started = True
            return
        if not self._started:
            self._started = True
            self._enter(first_phase(self.plan, prog.altitude_m, prog.landed), now)
        # Catch up (one transition per call in the machine): after a link loss or a coarse
        # sample several phases may have passed.
        for _ in range(len(Phase)):
            p = self._progress_now(snap, prog)
            nxt = next_phase(self.plan, self.phase, p)
            if nxt is self.phase:
                break
            self._enter(nxt, now)

    def _progress_now(self, snap: Snapshot, prog: Progress) -> Progress:
        elapsed = snap.time_s - self.phase_since_s
        altitude = prog.altitude_m
        if self.phase in (Phase.HOLD, Phase.CIRCLING) and self._left_hold(snap, prog):
            # The vehicle is visibly landing: its hold is over whatever our clock says (the sim's
            # speedup, or a hold shorter than the sample period).
            elapsed = math.inf
        if self.phase is Phase.RETURN and self._left_cruise(snap, prog):
            # Over home and already sinking below the return altitude: it arrived while we were
            # not looking (a link loss, a coarse sample). The machine wants arrival at altitude.
            altitude = self.plan.return_alt_m
        if elapsed == prog.time_in_phase_s and altitude == prog.altitude_m:
            return prog
        return Progress(
            prog.distance_m,
            altitude,
            elapsed,
            prog.landed,
            prog.in_fixed_wing,
            prog.transitioning,
        )

    def _left_hold(self, snap: Snapshot, prog: Progress) -> bool:
        step = self.plan.target_for(self.phase)
        if step is None or self.plan.params.land_delay_s < 0:
            return False
        sinking = snap.velocity_ned_m_s is not None and snap.velocity_ned_m_s[2] > 0.3
        below = prog.altitude_m < step.target_alt_m - 2 * self.plan.alt_acceptance_m
        return prog.landed or (sinking and below)

    def _approach_m(self) -> float:
        """A mission landing descends along its landing sequence, this far from touchdown."""
        dest = self.plan.destination
        return 0.0 if dest is None else dest.approach_m

    def _left_cruise(self, snap: Snapshot, prog: Progress) -> bool:
        plan = self.plan
        near = max(plan.arrival_radius_m, self._approach_m() + plan.params.acc_rad_m)
        if plan.fixed_wing_return and plan.airframe is not Airframe.MC:
            near = max(near, plan.params.loiter_radius_m)
        sinking = snap.velocity_ned_m_s is not None and snap.velocity_ned_m_s[2] > 0.3
        below = prog.altitude_m < plan.return_alt_m - plan.alt_acceptance_m
        return prog.distance_m <= near and (prog.landed or (sinking and below))

    def _enter(self, phase: Phase, now_s: float) -> None:
        self.phase = phase
        self.phase_since_s = now_s

    # -- statistics ---------------------------------------------------------------------------
    def _collect(self, snap: Snapshot, prog: Progress) -> None:
        alt = prog.altitude_m
        self._peak = alt if self._peak is None else max(self._peak, alt)
        if self.phase is Phase.RETURN:
            self._cruise.append(alt)
        ne = self._ne
        if ne is not None:
            # Steps of a metre or so on the plane tangent at home: the great circle would
            # differ in the ninth digit.
            if self._last_ne is not None:
                self._path_m += math.hypot(ne[0] - self._last_ne[0], ne[1] - self._last_ne[1])
            self._last_ne = ne
        self._track.add(prog.distance_m, alt)

    # -- conformance --------------------------------------------------------------------------
    def _conform(self, snap: Snapshot, prog: Progress) -> None:
        cfg, plan = self.config, self.plan
        fw = plan.fixed_wing_return
        grace = WARN_AFTER_FW_S if fw else WARN_AFTER_MC_S
        now = snap.time_s
        vel = snap.velocity_ned_m_s
        outbound = self.phase in (Phase.CLIMB, Phase.RETURN)
        far = prog.distance_m > max(plan.arrival_radius_m + 5.0, self._approach_m() + 10.0)

        off = prog.altitude_m - plan.return_alt_m
        cruising = self.phase is Phase.RETURN and now - self.phase_since_s > grace
        if self._approach_m() > 0:  # a mission landing flies its own altitudes near the end
            cruising = cruising and prog.distance_m > self._approach_m() + 10.0
        self._flag(
            Warn.OFF_ALTITUDE,
            cruising and abs(off) > cfg.cruise_tolerance_m,
            now,
            0.0,
            lambda: (
                f"cruising at {prog.altitude_m:.1f} m, {abs(off):.1f} m "
                f"{'above' if off > 0 else 'below'} the planned {plan.return_alt_m:.1f} m"
            ),
        )
        sink = vel[2] if vel is not None else 0.0
        limit = DESCENT_WARN_FW_M_S if fw else DESCENT_WARN_MC_M_S
        self._flag(
            Warn.DESCENDING_EARLY,
            outbound and far and sink > limit,
            now,
            WARN_AFTER_MC_S,
            lambda: f"descending at {sink:.1f} m/s {prog.distance_m:.0f} m before {cfg.where}",
        )
        away = False
        if vel is not None and self._ne is not None and outbound and far:
            north, east = self._ne
            radial = (vel[0] * north + vel[1] * east) / max(math.hypot(north, east), 1e-6)
            away = radial > 0.5 and (fw or self.phase is Phase.RETURN)
        homeward = outbound and far and self._heading_home(snap)
        self._flag(
            Warn.HEADING_HOME,
            homeward,
            now,
            grace,
            lambda: (
                f"PX4 is heading home, not to {cfg.where} (PX4 1.16 does not always use its "
                "rally points); it should still land safely at home"
            ),
        )
        self._flag(
            Warn.HEADING_AWAY,
            away and not homeward,
            now,
            grace,
            lambda: f"heading away from {cfg.where} ({prog.distance_m:.0f} m out)",
        )

        self._terrain_flag(snap, now)

    def _terrain_flag(self, snap: Snapshot, now_s: float) -> None:
        """Closer to the DEM's ground than the margin, on the way (not while landing)."""
        watch, pos = self.config.terrain, snap.position
        if watch is None or pos is None:
            return
        clearance = watch.clearance_m(pos.lat_deg, pos.lon_deg, pos.alt_amsl_m)
        low = clearance is not None and clearance < watch.margin_m
        self._flag(
            Warn.TERRAIN, low and self.phase in (Phase.CLIMB, Phase.RETURN), now_s, 0.0,
            lambda: f"{clearance:.0f} m over the ground, below the {watch.margin_m:g} m "
            "terrain margin",
        )

    def _heading_home(self, snap: Snapshot) -> bool:
        """The track points at home and not at the destination (when they differ)."""
        cfg, vel, pos = self.config, snap.velocity_ned_m_s, snap.position
        if not cfg.elsewhere or cfg.real_home is None or vel is None or pos is None:
            return False
        if math.hypot(vel[0], vel[1]) < 1.0:
            return False
        track = math.atan2(vel[1], vel[0])

        def off(target: GeoPoint) -> float:
            n, e = ned_from(pos.lat_deg, pos.lon_deg, target.lat_deg, target.lon_deg)
            return abs((math.atan2(e, n) - track + math.pi) % (2 * math.pi) - math.pi)

        cone = math.radians(HEADING_HOME_CONE_DEG)
        return off(cfg.real_home) < cone and off(cfg.home) > 2 * cone

    def _flag(self, kind: Warn, condition: bool, now_s: float, hold_s: float, text: object) -> None:
        held = self._warn_timers[kind].held_for(condition, now_s)
        if condition and held >= hold_s:
            message = str(text()) if callable(text) else str(text)
            self._warnings[kind] = message
            self._seen.setdefault(kind, message)
        elif not condition:
            self._warnings.pop(kind, None)

    # -- endings ------------------------------------------------------------------------------
    def _judge(self, snap: Snapshot, prog: Progress) -> None:
        self._last_velocity = snap.velocity_ned_m_s
        cfg, plan = self.config, self.plan
        if cfg.fallback:
            # rtlctl is flying: the fallback decides every ending (it is still disarming, or
            # handling the link) — stopping the watch early would stop it mid-flight.
            if prog.landed and self.phase in (Phase.LAND, Phase.LANDED):
                self._landing_distance = prog.distance_m
                if cfg.elsewhere and cfg.real_home is not None and snap.position is not None:
                    self._landing_home_distance = distance_to(cfg.real_home, snap.position)
            return
        if prog.landed and self.phase is not Phase.IDLE:
            self._landed(prog, snap)
            return
        if self.phase is Phase.LANDED:
            self._landed(prog, snap)
            return
        mode = snap.flight_mode
        if cfg.attached and prog.landed and self.phase is Phase.IDLE and mode is FlightMode.RETURN:
            # Attached after the touchdown: on the ground in Return is how PX4's return ends
            # (it switches to Hold next), not a return waiting to start.
            self._landed(prog, snap)
            return
        if mode in PILOT_MODES:
            self._outcome = Outcome(
                ExitCode.PILOT_TOOK_OVER,
                f"the pilot took over: mode changed to {mode.value} "
                f"{prog.distance_m:.0f} m from home at {prog.altitude_m:.0f} m; "
                "the return is over and the pilot has control",
            )
            return
        if mode not in (FlightMode.RETURN, FlightMode.UNKNOWN):
            self._outcome = Outcome(
                ExitCode.MODE_CHANGED,
                f"the return ended: mode changed to {mode.value} "
                f"{prog.distance_m:.0f} m from home at {prog.altitude_m:.0f} m (a failsafe "
                "or another ground station); check the vehicle's messages",
            )
            return
        if not snap.armed and snap.flight_mode is not FlightMode.UNKNOWN:
            self._outcome = Outcome(
                ExitCode.MODE_CHANGED, "the vehicle disarmed in the air; check it at once"
            )
            return
        dest = plan.destination
        if dest is not None and dest.hovers and self.phase is Phase.HOLD:
            self._outcome = Outcome(
                ExitCode.MODE_CHANGED,
                f"Return is hovering in place at {prog.altitude_m:.0f} m instead of returning: "
                f"{dest.hazard}; take control",
            )
            return
        if self._holding_at_end(prog):
            what = f"circling {cfg.where}" if self.phase is Phase.CIRCLING else "holding"
            where = "" if self.phase is Phase.CIRCLING else f" over {cfg.where}"
            why = "RTL_LAND_DELAY -1" if plan.rule.is_px4 else (
                "RTL_ALT_FINAL above 0" if self.phase is Phase.DESCEND
                else "RTL_LOIT_TIME negative")
            self._outcome = Outcome(
                ExitCode.OK,
                f"{what} at {prog.altitude_m:.0f} m{where} ({why}: the configured end); "
                "the vehicle stays there until the pilot takes it",
            )

    _last_velocity: tuple[float, float, float] | None = None

    def _holding_at_end(self, prog: Progress) -> bool:
        """A return that never lands has reached where it stays: PX4's endless hold or circle,
        or ArduCopter's hover at RTL_ALT_FINAL once its final descent arrived there."""
        plan = self.plan
        if plan.ending not in (Ending.HOLD, Ending.CIRCLE) or not plan.steps:
            return False
        if self.phase in (Phase.HOLD, Phase.CIRCLING) and plan.rule.is_px4:
            return True
        last = plan.steps[-1]
        # ArduCopter's final descent ends within 0.2 m of RTL_ALT_FINAL (descent_run)
        at_final = abs(prog.altitude_m - last.target_alt_m) <= min(plan.alt_acceptance_m, 0.4)
        if self.phase is last.phase:
            return at_final
        # Watching from the middle (`rtlctl watch`, a slow start): already hovering there.
        v = self._last_velocity
        still = v is not None and abs(v[2]) < 0.3 and math.hypot(v[0], v[1]) < 0.5
        return (not plan.rule.is_px4 and self.phase is not Phase.IDLE and at_final and still
                and prog.distance_m <= plan.arrival_radius_m)

    def _landed(self, prog: Progress, snap: Snapshot | None = None) -> None:
        if self.phase is not Phase.LANDED:
            self._enter(Phase.LANDED, self._now_s)
        self._landing_distance = prog.distance_m
        cfg = self.config
        from_home = None
        if cfg.elsewhere and cfg.real_home is not None and snap is not None and snap.position:
            from_home = distance_to(cfg.real_home, snap.position)
            self._landing_home_distance = from_home
        if prog.distance_m <= cfg.landing_radius_m:
            also = "" if from_home is None else f" ({from_home:.0f} m from home)"
            self._outcome = Outcome(
                ExitCode.OK, f"landed {prog.distance_m:.1f} m from {cfg.where}{also}"
            )
        elif from_home is not None and from_home <= cfg.landing_radius_m:
            self._outcome = Outcome(
                ExitCode.OK,
                f"landed {from_home:.1f} m from home, not at {cfg.where} "
                f"({prog.distance_m:.0f} m away): PX4 chose home (PX4 1.16 does not always use "
                "its rally points)",
            )
        else:
            self._outcome = Outcome(
                ExitCode.MODE_CHANGED,
                f"landed {prog.distance_m:.0f} m from {cfg.where}, not at {cfg.where} (more than "
                f"NAV_ACC_RAD + {LANDING_MARGIN_M:g} m); go and get it",
            )

    # -- outputs ------------------------------------------------------------------------------
    def _state(
        self, snap: Snapshot, prog: Progress | None, link_lost: bool, changed: bool
    ) -> MonitorState:
        plan = self.plan
        step = plan.target_for(self.phase)
        target = step.target_alt_m if step is not None else plan.return_alt_m
        ground = climb = None
        vel = snap.velocity_ned_m_s
        if vel is not None:
            ground = math.hypot(vel[0], vel[1])
            climb = -vel[2]
        distance = prog.distance_m if prog is not None else None
        altitude = prog.altitude_m if prog is not None else None
        return MonitorState(
            elapsed_s=snap.time_s - self.start_s,
            snapshot=snap,
            phase=self.phase,
            phase_elapsed_s=snap.time_s - self.phase_since_s,
            phase_changed=changed,
            distance_m=distance,
            altitude_m=altitude,
            target_alt_m=target,
            ground_speed_m_s=ground,
            climb_m_s=climb,
            eta_home_s=self._eta(distance, altitude, ground, snap),
            progress=self._progress_fraction(distance),
            link_lost=link_lost,
            link_age_s=snap.heartbeat_age_s,
            warnings=tuple(self._warnings.items()),
            texts=self._frozen_texts(),
            texts_total=self._texts_total,
            profile=self._track.frozen,
            outcome=self._outcome,
            fallback=self.config.fallback,
        )

    def _frozen_texts(self) -> tuple[tuple[float, str], ...]:
        """The kept texts as a tuple, copied only when one was added (not per sample)."""
        if self._texts_frozen is None:
            self._texts_frozen = tuple(self._texts)
        return self._texts_frozen

    def _eta(
        self, distance: float | None, altitude: float | None, ground: float | None, snap: Snapshot
    ) -> float | None:
        if distance is None or altitude is None:
            return None
        plan = self.plan
        if self.phase not in (Phase.IDLE, Phase.CLIMB, Phase.RETURN):
            return 0.0
        remaining = max(0.0, distance - plan.arrival_radius_m)
        ret_step = plan.target_for(Phase.RETURN)
        speed = None
        if ret_step is not None and ret_step.duration_s > 0 and ret_step.horizontal_m > 0:
            speed = ret_step.horizontal_m / ret_step.duration_s
        closing = self._closing_speed(distance, snap)
        if self.phase is Phase.RETURN and closing is not None and closing > 0.5:
            speed = closing
        if speed is None or speed <= 0:
            return None
        climb_s = 0.0
        climb_step = plan.target_for(Phase.CLIMB)
        if self.phase is Phase.CLIMB and climb_step is not None and not plan.fixed_wing_return:
            rate = (climb_step.target_alt_m - plan.start_alt_m) / max(climb_step.duration_s, 1e-6)
            climb_s = max(0.0, plan.return_alt_m - altitude) / max(rate, 1e-6)
        return climb_s + remaining / speed

    def _closing_speed(self, distance: float, snap: Snapshot) -> float | None:
        vel = snap.velocity_ned_m_s
        if vel is None or self._ne is None:
            return None
        north, east = self._ne
        norm = math.hypot(north, east)
        if norm < 1e-6:
            return None
        return -(vel[0] * north + vel[1] * east) / norm

    def _progress_fraction(self, distance: float | None) -> float:
        start = self.plan.distance_m
        if distance is None or start <= 0:
            return 1.0 if self.phase not in (Phase.IDLE, Phase.CLIMB) else 0.0
        return max(0.0, min(1.0, 1.0 - distance / start))

    def summary(self, outcome: Outcome | None = None) -> Summary:
        final = outcome or self._outcome or Outcome(ExitCode.OK, "stopped watching")
        last = self._last
        return Summary(
            duration_s=(last.snapshot.time_s if last else self._now_s) - self.start_s,
            peak_alt_m=self._peak,
            cruise_alt_m=statistics.median(self._cruise) if self._cruise else None,
            planned_return_alt_m=self.plan.return_alt_m,
            landing_distance_m=self._landing_distance,
            path_length_m=self._path_m,
            final_phase=self.phase,
            outcome=final,
            warnings_seen=tuple(self._seen.values()),
            fallback=self.config.fallback,
            destination=self.config.where,
            landing_home_distance_m=self._landing_home_distance,
        )


def deadline_for(plan: Plan) -> float:
    """How long (ground seconds) a return may take before watching gives up with exit 8.

    Three times the plan's estimate plus two minutes: generous (winds, a slow climb) but finite,
    so a vehicle that hovers in Return doing nothing is noticed.
    """
    return 3.0 * plan.time_estimate_s + 120.0
