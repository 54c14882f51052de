"""OffboardReturn: rtlctl flies the return itself, through Offboard, when the autopilot cannot.

One loop at a fixed rate does everything, in this order each tick: read the cached snapshot, act
on a halt (the link stops itself the moment the vehicle leaves Offboard or the pilot moves the
sticks), advance the phase with `returnlogic.next_phase`, send the phase's setpoint. Commands
that wait for an acknowledgement (start Offboard, Land, transition) run as tasks beside the loop,
so the stream never pauses while the vehicle thinks.

The tick is a small state machine in PX4 navigator's style: `_fly` calls one method per step
(`_check_halt`, `_collect_pending`, `_advance_stage`, `_check_link`, `_check_battery`,
`_advance_phase`, `_send_setpoint`), each stage/phase has its own small method, and every
transition is one assignment to `_stage` or one `_enter(phase)`. What a step needs from earlier
ticks lives in one `_Flight`.

What the loop never does: read a parameter, decide a return altitude, or send anything after the
vehicle left Offboard on its own. The plan is the pure module's; the fallback only follows it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

from rtlctl.base.errors import (
    LinkLostError,
    ModeChangedError,
    PilotTookOverError,
    RefusedError,
    RtlctlError,
)
from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, Snapshot, VtolState
from rtlctl.core.returnlogic import (
    Airframe,
    Ending,
    Phase,
    Plan,
    Progress,
    first_phase,
    ned_from,
    next_phase,
)
from rtlctl.fallback.safety import (
    PILOT_MODES,
    LinkLossAction,
    battery_critical,
    mode_verdict,
    refusal,
    sticks_stop,
    sticks_take_over,
)
from rtlctl.fallback.setpoints import DEFAULT_LEAD_S, Track
from rtlctl.fallback.setup import loss_action_from

if TYPE_CHECKING:
    from rtlctl.vehicle.connection import Vehicle
    from rtlctl.vehicle.offboard import OffboardLink

DEFAULT_RATE_HZ = 20.0  # twice PX4's 10 Hz guidance, so one lost packet never makes a gap
PRIME_S = 1.2  # PX4 enters Offboard after ~1 s of setpoints
START_CONFIRM_S = 5.0  # the mode must show OFFBOARD this long after start() at most
LINK_QUIET_S = 3.0  # no heartbeat this long: LINK LOST (MAVSDK's own timeout)
LINK_BACK_S = 1.5
DEFAULT_LINK_TIMEOUT_S = 20.0
LAND_ALIGN_M = 1.0  # be this close over home before the autopilot's Land
LAND_ALIGN_SPEED_M_S = 0.5
ACTION_TIMEOUT_S = 8.0


class Stage(Enum):
    PRIMING = "priming"  # streaming before start(): PX4 wants ~1 s of setpoints
    STARTING = "starting"  # start() sent; waiting for the heartbeat to say OFFBOARD
    FLYING = "flying"  # in Offboard, following the plan
    ALIGNING = "aligning"  # LAND: over home first, then the autopilot's Land
    LANDING_REQUESTED = "landing-requested"  # Land sent, still in Offboard
    AUTOPILOT_LANDING = "autopilot-landing"  # the vehicle's Land mode flies; rtlctl watches
    OFFBOARD_DESCENT = "offboard-descent"  # no Land mode: rtlctl descends to touchdown
    DONE = "done"


# once here, the autopilot flies (or flew) the vehicle: a halt is expected, not news
_AUTOPILOT_FLIES = (Stage.AUTOPILOT_LANDING, Stage.DONE)


@dataclass(frozen=True)
class FallbackResult:
    ending: str  # "landed", "holding", "circling"
    phase: Phase
    duration_s: float
    peak_alt_m: float  # above home
    path_length_m: float
    distance_from_home_m: float  # where it ended (landed: the touchdown point)
    setpoints_sent: int
    critical_battery: bool
    message: str


@dataclass(slots=True)
class _Flight:
    """What one flight carries from tick to tick, so each step is a method of one argument."""

    # fixed for the flight
    track: Track
    link: OffboardLink
    loss: LinkLossAction
    crit_fraction: float | None
    home_amsl_m: float
    started_wall_s: float
    # this tick's sample (position/alt_m keep the last known when the snapshot has none)
    snap: Snapshot
    position: GeoPoint
    alt_m: float
    now: float = 0.0
    landed: bool = False
    # carried across ticks
    peak_m: float = 0.0
    path_m: float = 0.0
    last_ne: tuple[float, float] = (0.0, 0.0)
    phase_t0: float = 0.0  # vehicle clock at the current phase's start
    pending: asyncio.Task[None] | None = None  # the command running beside the loop
    start_deadline_s: float = 0.0
    link_lost_since: float | None = None


def _phase_event(plan: Plan, phase: Phase, track: Track) -> str:
    alt = track.altitude_for(phase)
    text = {
        Phase.CLIMB: f"climb to {alt:.0f} m",
        Phase.RETURN: f"return at {alt:.0f} m",
        Phase.DESCEND: f"descend to {alt:.0f} m",
        Phase.TRANSITION: "transition to multicopter",
        Phase.HOLD: (
            "hold over home until you end it (Ctrl-C → Hold)"
            if plan.params.land_delay_s < 0
            else f"hold {plan.params.land_delay_s:g} s over home"
        ),
        Phase.LAND: "land at home",
        Phase.LANDED: "landed",
        Phase.CIRCLING: (
            f"circling home at {alt:.0f} m, radius {plan.params.loiter_radius_m:.0f} m"
        ),
    }.get(phase, phase.value.lower())
    return f"FALLBACK: {text}"


class OffboardReturn:
    """Flies `plan` from `start` to `home` with Offboard setpoints; yields to the pilot at once."""

    def __init__(
        self,
        vehicle: Vehicle,
        plan: Plan,
        *,
        vehicle_params: Mapping[str, float],
        home: GeoPoint | None = None,
        start: GeoPoint | None = None,
        params_source: str = "vehicle parameters",
        on_event: Callable[[str], None] | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
        link_timeout_s: float = DEFAULT_LINK_TIMEOUT_S,
        stop_when_holding_s: float | None = None,
        lead_s: float = DEFAULT_LEAD_S,
        link_factory: Callable[[Vehicle], OffboardLink] | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.plan = plan
        # home/start default to the vehicle's when run() begins (the plan was made from them)
        self._home_arg = home
        self._start_arg = start
        self.home: GeoPoint = home or GeoPoint(0.0, 0.0, 0.0)
        self.start: GeoPoint = start or self.home
        self.params_source = params_source
        self.events: list[str] = []
        self._on_event = on_event
        self._vehicle_params = vehicle_params
        self._period_s = 1.0 / max(10.0, rate_hz)
        self._link_timeout_s = link_timeout_s
        self._stop_when_holding_s = stop_when_holding_s
        self._lead_s = lead_s
        self._link_factory = link_factory
        self._phase = Phase.IDLE
        self._stage = Stage.PRIMING
        self._link: OffboardLink | None = None
        self.critical_battery = False
        self._align_alt_m = 0.0

    # -- what the dashboard reads -------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def stage(self) -> str:
        return self._stage.value

    @property
    def setpoints_sent(self) -> int:
        return 0 if self._link is None else self._link.sent

    @property
    def last_setpoint_wall_s(self) -> float | None:
        return None if self._link is None else self._link.last_sent_wall_s

    def _event(self, text: str) -> None:
        self.events.append(text)
        if self._on_event is not None:
            with contextlib.suppress(Exception):
                self._on_event(text)

    # -- the run ------------------------------------------------------------------------------
    async def run(self) -> FallbackResult:
        snap = self.vehicle.snapshot()
        refused = refusal(snap)
        if refused is not None:
            raise refused
        assert snap.home is not None and snap.position is not None  # refusal() checked
        self.home = self._home_arg or snap.home
        self.start = self._start_arg or snap.position
        values = dict(self._vehicle_params)
        fw = self.plan.fixed_wing_return
        cruise = values.get("FW_AIRSPD_TRIM" if fw else "MPC_XY_CRUISE", 15.0 if fw else 5.0)
        track = Track.build(
            self.plan,
            self.home,
            self.start,
            cruise_m_s=cruise,
            land_speed_m_s=values.get("MPC_LAND_SPEED", 0.7),
            lead_s=self._lead_s,
        )
        if self._link_factory is not None:
            link = self._link_factory(self.vehicle)
        else:
            from rtlctl.vehicle.offboard import OffboardLink

            link = OffboardLink(self.vehicle)
        self._link = link
        try:
            return await self._fly(track, values, snap)
        finally:
            link.close()

    async def _fly(
        self, track: Track, values: Mapping[str, float], first: Snapshot
    ) -> FallbackResult:
        """One tick: sample, then each step in a fixed order, then the setpoint, then sleep.

        Only a halt, a finished command and the end of the flight await anything; the steps in
        between are plain calls, so the stream's timing is the loop's alone.
        """
        plan, link, vehicle = self.plan, self._link, self.vehicle
        assert link is not None and first.position is not None
        override = values.get("COM_RC_OVERRIDE")
        override_bits = None if override is None else round(override)
        home_amsl = self.home.alt_amsl_m
        wake = asyncio.Event()
        link.on_halt(wake.set)

        alt0 = first.position.alt_amsl_m - home_amsl
        f = _Flight(
            track=track,
            link=link,
            loss=loss_action_from(values),
            crit_fraction=values.get("BAT_CRIT_THR"),
            home_amsl_m=home_amsl,
            started_wall_s=time.monotonic(),
            snap=first,
            position=first.position,
            alt_m=alt0,
            peak_m=alt0,
            last_ne=track.local(first.position.lat_deg, first.position.lon_deg),
        )
        self._event(
            f"FALLBACK — rtlctl is flying: {plan.rule.label}, params from "
            f"{self.params_source}; return altitude {plan.return_alt_m:.1f} m"
        )
        self._enter(first_phase(plan, alt0, landed=False), track)
        f.phase_t0 = self._vclock(link)
        link.guard_modes(frozenset({first.flight_mode, FlightMode.OFFBOARD}))
        link.guard_sticks(sticks_take_over(override_bits, critical_battery=False))

        next_tick = time.monotonic()
        try:
            while True:
                self._sample(f, time.monotonic(), vehicle.snapshot())
                if link.halted and self._stage not in _AUTOPILOT_FLIES:
                    await self._check_halt(f)  # 1. only returns when the autopilot lands
                if f.pending is not None and f.pending.done():
                    await self._collect_pending(f)  # 2.
                result = self._advance_stage(f)  # 3.
                if result is not None:
                    await self._leave_in_hold()
                    return result
                self._check_link(f)  # 4.
                self._check_battery(f)  # 5.
                finish = self._advance_phase(f)  # 6.
                if finish is not None:
                    return await finish(f)
                self._send_setpoint(f)  # 7.

                next_tick += self._period_s
                delay = next_tick - time.monotonic()
                if delay < -self._period_s:  # fell behind (a busy machine): don't burst
                    next_tick = time.monotonic()
                    delay = 0.0
                wake.clear()
                if delay > 0:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(wake.wait(), delay)
        except asyncio.CancelledError:
            result = await self._stop_on_ctrl_c(f)
            if result is not None:
                return result
            raise
        finally:
            if f.pending is not None and not f.pending.done():
                f.pending.cancel()

    # -- the steps of a tick, in order ---------------------------------------------------------
    def _sample(self, f: _Flight, now: float, snap: Snapshot) -> None:
        f.now = now
        f.snap = snap
        if snap.position is not None:
            f.position = position = snap.position
            f.alt_m = alt = position.alt_amsl_m - f.home_amsl_m
            f.peak_m = max(f.peak_m, alt)
            ne = f.track.local(position.lat_deg, position.lon_deg)
            f.path_m += math.hypot(ne[0] - f.last_ne[0], ne[1] - f.last_ne[1])
            f.last_ne = ne
        else:
            f.alt_m = f.position.alt_amsl_m - f.home_amsl_m
        f.landed = snap.on_ground

    async def _check_halt(self, f: _Flight) -> None:
        """1. The link already stopped sending; decide what it means (raises unless landing)."""
        await self._on_halted(f.link, f.snap, f.loss, f.link_lost_since)
        self._enter(Phase.LAND, f.track, quiet=True)

    async def _collect_pending(self, f: _Flight) -> None:
        """2. A command that ran beside the loop finished: act on its failure."""
        assert f.pending is not None
        task, f.pending = f.pending, None
        error = task.exception()
        if self._stage is Stage.STARTING and error is not None:
            f.link.halt("Offboard refused")
            raise error
        if self._stage is Stage.LANDING_REQUESTED and error is not None:
            self._event(
                "FALLBACK: the autopilot has no Land here "
                f"({getattr(error, 'message', error)}); rtlctl descends to touchdown"
            )
            f.link.guard_modes(frozenset({FlightMode.OFFBOARD}))
            self._stage = Stage.OFFBOARD_DESCENT
        elif self._phase is Phase.TRANSITION and error is not None:
            await self._hold_and_halt(f.link, "transition refused")
            raise RefusedError(
                f"the vehicle refused the transition to multicopter "
                f"({getattr(error, 'message', error)}); rtlctl switched it to Hold"
            )

    def _advance_stage(self, f: _Flight) -> FallbackResult | None:
        """3. The stages that move on their own (not by the plan): into Offboard, out by Land."""
        stage = self._stage
        if stage is Stage.PRIMING:
            self._stage_priming(f)
        elif stage is Stage.STARTING:
            self._stage_starting(f)
        elif stage is Stage.AUTOPILOT_LANDING:
            return self._watch_autopilot_landing(f)
        return None

    def _stage_priming(self, f: _Flight) -> None:
        if f.now - f.started_wall_s >= PRIME_S:
            f.pending = asyncio.create_task(f.link.start())
            self._stage = Stage.STARTING
            f.start_deadline_s = f.now + START_CONFIRM_S

    def _stage_starting(self, f: _Flight) -> None:
        if f.link.mode is FlightMode.OFFBOARD:
            self._stage = Stage.FLYING
            f.link.guard_modes(frozenset({FlightMode.OFFBOARD}))
            self._event("FALLBACK: in Offboard")
            f.phase_t0 = self._vclock(f.link)
        elif f.now > f.start_deadline_s:
            f.link.halt("Offboard never engaged")
            raise RefusedError(
                "the vehicle did not switch to Offboard within "
                f"{START_CONFIRM_S:g} s of the request: it may not support it; "
                "check its messages"
            )

    def _check_link(self, f: _Flight) -> None:
        """4. Link health (streaming continues while the vehicle is quiet: harmless)."""
        link, now = f.link, f.now
        hb_age = link.heartbeat_age_s
        if hb_age is not None and hb_age > LINK_QUIET_S and not link.halted:
            if f.link_lost_since is None:
                f.link_lost_since = now - hb_age
                self._event(
                    f"FALLBACK: LINK LOST (no heartbeat for {hb_age:.1f} s) — "
                    f"still sending; {f.loss.summary}"
                )
            elif now - f.link_lost_since > self._link_timeout_s:
                link.halt("link lost")
                raise LinkLostError(
                    f"link lost for {now - f.link_lost_since:.0f} s and not back: the "
                    f"vehicle {f.loss.does}; rtlctl stopped sending; check the link"
                )
        elif f.link_lost_since is not None and hb_age is not None and hb_age < LINK_BACK_S:
            self._event(
                f"FALLBACK: link back after {now - f.link_lost_since:.1f} s; "
                f"vehicle still in {link.mode.value}"
            )
            f.link_lost_since = None

    def _check_battery(self, f: _Flight) -> None:
        """5. Critical battery → straight to landing (PX4 ignores the sticks then)."""
        if (
            not self.critical_battery
            and self._stage in (Stage.FLYING, Stage.ALIGNING)
            and battery_critical(f.snap.battery_percent, f.crit_fraction)
        ):
            self.critical_battery = True
            f.link.guard_sticks(False)
            self._event("FALLBACK: critical battery — landing now, as PX4 does")
            self._enter(Phase.LAND, f.track, quiet=True)
            self._align_alt_m = f.alt_m
            f.pending = self._request_land(f.link)

    def _advance_phase(self, f: _Flight) -> Callable[[_Flight], Awaitable[FallbackResult]] | None:
        """6. The phase machine, only while the vehicle follows rtlctl and is heard.

        Returns how the flight ends when it does (awaited by the loop), else None.
        """
        if self._stage in (Stage.FLYING, Stage.OFFBOARD_DESCENT) and f.link_lost_since is None:
            return self._follow_plan(f)
        if self._stage is Stage.ALIGNING:
            self._stage_aligning(f)
        return None

    def _follow_plan(self, f: _Flight) -> Callable[[_Flight], Awaitable[FallbackResult]] | None:
        plan, snap = self.plan, f.snap
        t_in = self._vclock(f.link) - f.phase_t0
        progress = Progress(
            distance_m=f.track.distance_to_home_m(f.position),
            altitude_m=f.alt_m,
            time_in_phase_s=t_in,
            landed=f.landed,
            in_fixed_wing=snap.vtol_state is VtolState.FW,
            transitioning=snap.vtol_state
            in (VtolState.TRANSITION_TO_FW, VtolState.TRANSITION_TO_MC),
        )
        nxt = next_phase(plan, self._phase, progress)
        if nxt is not self._phase:
            self._transition(f, nxt)
        if self._stage is Stage.OFFBOARD_DESCENT and f.landed:
            return self._touch_down
        endless = (
            plan.ending in (Ending.HOLD, Ending.CIRCLE)
            and self._phase in (Phase.HOLD, Phase.CIRCLING)
            and plan.params.land_delay_s < 0
        )
        if endless and self._stop_when_holding_s is not None and t_in >= self._stop_when_holding_s:
            return self._stop_holding
        return None

    def _transition(self, f: _Flight, nxt: Phase) -> None:
        """Enter the plan's next phase and start what it needs from the autopilot."""
        self._enter(nxt, f.track)
        f.phase_t0 = self._vclock(f.link)
        if nxt is Phase.TRANSITION:
            f.pending = asyncio.create_task(self.vehicle.transition_to_multicopter())
        elif nxt is Phase.LAND:
            if self.plan.fixed_wing_return and self.plan.airframe is Airframe.FW:
                f.pending = self._request_land(f.link)
            else:
                self._stage = Stage.ALIGNING
                self._align_alt_m = f.alt_m

    def _stage_aligning(self, f: _Flight) -> None:
        d = f.track.distance_to_home_m(f.position)
        v = f.snap.velocity_ned_m_s
        speed = math.hypot(v[0], v[1]) if v is not None else 0.0
        if d <= LAND_ALIGN_M and speed <= LAND_ALIGN_SPEED_M_S:
            f.pending = self._request_land(f.link)

    def _send_setpoint(self, f: _Flight) -> None:
        """7. The setpoint (never once the link halted)."""
        link = f.link
        if not link.halted:
            if self._stage is Stage.ALIGNING or self._stage is Stage.LANDING_REQUESTED:
                sp = f.track.over_home(self._align_alt_m)
            else:
                sp = f.track.setpoint(self._phase, f.position)
            link.send(sp)

    # -- how a flight ends ---------------------------------------------------------------------
    async def _touch_down(self, f: _Flight) -> FallbackResult:
        f.link.halt("touchdown")
        self._enter(Phase.LANDED, f.track)
        with contextlib.suppress(RtlctlError, TimeoutError):
            await asyncio.wait_for(self.vehicle.disarm(), ACTION_TIMEOUT_S)
        await self._leave_in_hold()
        return self._result("landed", f)

    async def _leave_in_hold(self) -> None:
        """After touchdown, leave the vehicle where PX4's own Return leaves it: in Hold. PX4
        stays in OFFBOARD once disarmed (and a later arm would start in it), so say Hold."""
        if self.vehicle.snapshot().flight_mode is FlightMode.HOLD:
            return
        try:
            await asyncio.wait_for(self.vehicle.hold(), ACTION_TIMEOUT_S)
        except (RtlctlError, TimeoutError) as exc:
            mode = self.vehicle.snapshot().flight_mode.value
            self._event(
                f"FALLBACK: landed; Hold refused ({getattr(exc, 'message', exc)}), the vehicle "
                f"stays in {mode}"
            )
            return
        self._event("FALLBACK: landed; the vehicle is in Hold, as after PX4's own Return")

    async def _stop_holding(self, f: _Flight) -> FallbackResult:
        await self._hold_and_halt(f.link, "holding time over")
        self._event("FALLBACK: holding time over; the vehicle is in Hold")
        return self._result("circling" if self._phase is Phase.CIRCLING else "holding", f)

    async def _stop_on_ctrl_c(self, f: _Flight) -> FallbackResult | None:
        """Ctrl-C: leave the vehicle as it was, or in Hold; a result only if holding was the end."""
        link = f.link
        endless = self._phase in (Phase.HOLD, Phase.CIRCLING) and self.plan.params.land_delay_s < 0
        if self._stage in (Stage.PRIMING, Stage.STARTING) and link.mode is not FlightMode.OFFBOARD:
            link.halt("Ctrl-C")
            self._event("FALLBACK: stopped before Offboard engaged; the vehicle is as it was")
        elif not link.halted:
            await self._hold_and_halt(link, "Ctrl-C")
            self._event("FALLBACK: Ctrl-C — rtlctl switched the vehicle to Hold and stopped")
        if endless:
            return self._result("circling" if self._phase is Phase.CIRCLING else "holding", f)
        return None

    # -- pieces of the loop --------------------------------------------------------------------
    def _enter(self, phase: Phase, track: Track, *, quiet: bool = False) -> None:
        if phase is self._phase:
            return
        self._phase = phase
        if not quiet:
            self._event(_phase_event(self.plan, phase, track))

    def _vclock(self, link: OffboardLink) -> float:
        """The vehicle's clock where it sends one (a sped-up sim), else ours."""
        t = link.vehicle_time_s
        return t if t else time.monotonic()

    def _request_land(self, link: OffboardLink) -> asyncio.Task[None]:
        self._stage = Stage.LANDING_REQUESTED
        link.guard_modes(frozenset({FlightMode.OFFBOARD}), frozenset({FlightMode.LAND}))
        return asyncio.create_task(self.vehicle.land())

    async def _hold_and_halt(self, link: OffboardLink, why: str) -> None:
        """Hand the vehicle to the autopilot's Hold while the stream still runs, then stop."""
        try:
            await asyncio.wait_for(self.vehicle.hold(), ACTION_TIMEOUT_S)
        except (RtlctlError, TimeoutError) as exc:
            self._event(f"FALLBACK: Hold refused ({getattr(exc, 'message', exc)}); stopping anyway")
        finally:
            link.halt(why)

    async def _on_halted(
        self,
        link: OffboardLink,
        snap: Snapshot,
        loss: LinkLossAction,
        link_lost_since: float | None,
    ) -> None:
        """The link stopped by itself: continue (Land engaged) or raise why (exit 5/6/7)."""
        cause = link.halt_cause
        if cause is None:
            raise ModeChangedError(
                f"rtlctl stopped sending setpoints; the vehicle is in {link.mode.value}"
            )
        landing = self._stage is Stage.LANDING_REQUESTED
        if landing and (not cause.armed or snap.landed_state is LandedState.ON_GROUND):
            # Land engaged, touched down and disarmed between two heartbeats (a sped-up sim)
            self._event("FALLBACK: the autopilot landed; rtlctl stopped sending setpoints")
            self._stage = Stage.AUTOPILOT_LANDING
            return
        if cause.kind == "expected" or (
            cause.kind == "mode"
            and cause.mode is FlightMode.LAND
            and (self.critical_battery or self._battery_text(link))
        ):
            if cause.kind != "expected":
                self.critical_battery = True
                self._event(
                    "FALLBACK: critical battery — the vehicle's failsafe is landing it; "
                    "rtlctl stopped sending setpoints"
                )
            else:
                self._event("FALLBACK: the autopilot is landing; rtlctl stopped sending setpoints")
            self._stage = Stage.AUTOPILOT_LANDING
            return
        timeout = loss.timeout_s if loss.timeout_s is not None else 1.0
        if cause.kind in ("mode", "text") and (
            cause.offboard_loss_text
            or cause.heartbeat_gap_s > timeout + 0.5
            or link_lost_since is not None
        ):
            gap = cause.heartbeat_gap_s
            raise LinkLostError(
                f"link lost{f' for {gap:.1f} s' if gap > 0 else ''}: the vehicle stopped "
                f"receiving rtlctl's setpoints and {loss.does}; it is now in "
                f"{cause.mode.value}; rtlctl stopped sending"
            )
        if cause.kind == "sticks":
            if link.mode is FlightMode.OFFBOARD:
                try:
                    await asyncio.wait_for(self.vehicle.set_position_mode(), ACTION_TIMEOUT_S)
                except (RtlctlError, TimeoutError):
                    raise PilotTookOverError(
                        "pilot has control: the sticks moved; rtlctl stopped sending setpoints "
                        f"but the switch to Position was refused — the vehicle {loss.does}"
                    ) from None
            raise sticks_stop().error
        if cause.kind == "text":
            raise PilotTookOverError(
                f"pilot has control: the vehicle said '{cause.detail}'; rtlctl stopped "
                "sending setpoints and sends nothing more"
            )
        if cause.kind == "mode":
            stop = mode_verdict(cause.mode, frozenset({FlightMode.OFFBOARD}))
            if stop is not None:
                raise stop.error
        raise ModeChangedError(
            f"rtlctl stopped sending setpoints ({cause.detail}); the vehicle is in "
            f"{link.mode.value}"
        )

    @staticmethod
    def _battery_text(link: OffboardLink) -> bool:
        return any("battery" in t.lower() for t in link.texts)

    def _watch_autopilot_landing(self, f: _Flight) -> FallbackResult | None:
        snap = f.snap
        if f.landed or not snap.armed:
            self._stage = Stage.DONE
            self._enter(Phase.LANDED, f.track)
            return self._result("landed", f)
        mode = snap.flight_mode
        if mode in PILOT_MODES:
            raise PilotTookOverError(
                f"pilot has control: the vehicle switched from Land to {mode.value} before "
                "touchdown"
            )
        if mode not in (FlightMode.LAND, FlightMode.OFFBOARD, FlightMode.UNKNOWN):
            raise ModeChangedError(
                f"the vehicle left Land for {mode.value} before touchdown (a failsafe or another "
                "ground station); check it"
            )
        return None

    def _result(self, ending: str, f: _Flight) -> FallbackResult:
        position, peak = f.position, f.peak_m
        n, e = ned_from(self.home.lat_deg, self.home.lon_deg, position.lat_deg, position.lon_deg)
        distance = math.hypot(n, e)
        duration = time.monotonic() - f.started_wall_s
        where = {
            "landed": f"landed {distance:.1f} m from home",
            "holding": f"held over home ({distance:.1f} m off), now in Hold",
            "circling": f"circled home, now in Hold {distance:.0f} m from home",
        }[ending]
        if self.critical_battery:
            where += " (critical battery)"
        return FallbackResult(
            ending=ending,
            phase=self._phase,
            duration_s=duration,
            peak_alt_m=peak,
            path_length_m=f.path_m,
            distance_from_home_m=distance,
            setpoints_sent=self.setpoints_sent,
            critical_battery=self.critical_battery,
            message=f"FALLBACK: {where}; peak {peak:.1f} m, {self.setpoints_sent} setpoints",
        )
