"""OffboardReturn: rtlctl flies the return itself, through Offboard, when the autopilot cannot.

One loop at a fixed rate does everything, in this order each tick: read the cached snapshot, act
on a halt (the link stops itself the moment the vehicle leaves Offboard or the pilot moves the
sticks), advance the phase with `returnlogic.next_phase`, send the phase's setpoint. Commands
that wait for an acknowledgement (start Offboard, Land, transition) run as tasks beside the loop,
so the stream never pauses while the vehicle thinks.

What the loop never does: read a parameter, decide a return altitude, or send anything after the
vehicle left Offboard on its own. The plan is the pure module's; the fallback only follows it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

from rtlctl.errors import (
    LinkLostError,
    ModeChangedError,
    PilotTookOverError,
    RefusedError,
    RtlctlError,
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
from rtlctl.fallback.setup import loss_action_from, read_fallback_params
from rtlctl.returnlogic import (
    Airframe,
    Ending,
    Phase,
    Plan,
    Progress,
    first_phase,
    ned_from,
    next_phase,
)
from rtlctl.snapshot import FlightMode, GeoPoint, LandedState, Snapshot, VtolState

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
        home: GeoPoint | None = None,
        start: GeoPoint | None = None,
        params_source: str = "vehicle parameters",
        on_event: Callable[[str], None] | None = None,
        vehicle_params: Mapping[str, float] | None = None,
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
        values = (
            dict(self._vehicle_params)
            if self._vehicle_params is not None
            else await read_fallback_params(self.vehicle)
        )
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
        plan, link, vehicle = self.plan, self._link, self.vehicle
        assert link is not None and first.position is not None
        loss = loss_action_from(values)
        override = values.get("COM_RC_OVERRIDE")
        override_bits = None if override is None else round(override)
        crit_fraction = values.get("BAT_CRIT_THR")
        home_amsl = self.home.alt_amsl_m
        wake = asyncio.Event()
        link.on_halt(wake.set)

        started_wall = time.monotonic()
        alt0 = first.position.alt_amsl_m - home_amsl
        self._event(
            f"FALLBACK — rtlctl is flying: {plan.rule.label}, params from "
            f"{self.params_source}; return altitude {plan.return_alt_m:.1f} m"
        )
        self._enter(first_phase(plan, alt0, landed=False), track)
        phase_t0 = self._vclock(link)
        link.guard_modes(frozenset({first.flight_mode, FlightMode.OFFBOARD}))
        link.guard_sticks(sticks_take_over(override_bits, critical_battery=False))

        pending: asyncio.Task[None] | None = None
        start_deadline = 0.0
        link_lost_since: float | None = None
        peak = alt0
        path = 0.0
        last_ne = track.local(first.position.lat_deg, first.position.lon_deg)
        position = first.position
        next_tick = time.monotonic()
        try:
            while True:
                now = time.monotonic()
                snap = vehicle.snapshot()
                if snap.position is not None:
                    position = snap.position
                    alt = position.alt_amsl_m - home_amsl
                    peak = max(peak, alt)
                    ne = track.local(position.lat_deg, position.lon_deg)
                    path += math.hypot(ne[0] - last_ne[0], ne[1] - last_ne[1])
                    last_ne = ne
                else:
                    alt = position.alt_amsl_m - home_amsl
                landed = snap.landed_state is LandedState.ON_GROUND or (
                    not snap.in_air and snap.landed_state is LandedState.UNKNOWN
                )

                # 1. a halt: the link already stopped sending; decide what it means.
                if link.halted and self._stage not in (Stage.AUTOPILOT_LANDING, Stage.DONE):
                    await self._on_halted(link, snap, loss, link_lost_since)
                    self._enter(Phase.LAND, track, quiet=True)  # only returns when landing

                # 2. commands running beside the loop
                if pending is not None and pending.done():
                    task, pending = pending, None
                    error = task.exception()
                    if self._stage is Stage.STARTING and error is not None:
                        link.halt("Offboard refused")
                        raise error
                    if self._stage is Stage.LANDING_REQUESTED and error is not None:
                        self._event(
                            "FALLBACK: the autopilot has no Land here "
                            f"({getattr(error, 'message', error)}); rtlctl descends to touchdown"
                        )
                        link.guard_modes(frozenset({FlightMode.OFFBOARD}))
                        self._stage = Stage.OFFBOARD_DESCENT
                    elif self._phase is Phase.TRANSITION and error is not None:
                        await self._hold_and_halt(link, "transition refused")
                        raise RefusedError(
                            f"the vehicle refused the transition to multicopter "
                            f"({getattr(error, 'message', error)}); rtlctl switched it to Hold"
                        )

                # 3. the stages
                if self._stage is Stage.PRIMING and now - started_wall >= PRIME_S:
                    pending = asyncio.create_task(link.start())
                    self._stage = Stage.STARTING
                    start_deadline = now + START_CONFIRM_S
                elif self._stage is Stage.STARTING:
                    if link.mode is FlightMode.OFFBOARD:
                        self._stage = Stage.FLYING
                        link.guard_modes(frozenset({FlightMode.OFFBOARD}))
                        self._event("FALLBACK: in Offboard")
                        phase_t0 = self._vclock(link)
                    elif now > start_deadline:
                        link.halt("Offboard never engaged")
                        raise RefusedError(
                            "the vehicle did not switch to Offboard within "
                            f"{START_CONFIRM_S:g} s of the request: it may not support it; "
                            "check its messages"
                        )
                elif self._stage is Stage.AUTOPILOT_LANDING:
                    result = self._watch_autopilot_landing(
                        snap, landed, track, position, started_wall, peak, path
                    )
                    if result is not None:
                        return result

                # 4. link health (streaming continues while the vehicle is quiet: harmless)
                hb_age = link.heartbeat_age_s
                if hb_age is not None and hb_age > LINK_QUIET_S and not link.halted:
                    if link_lost_since is None:
                        link_lost_since = now - hb_age
                        self._event(
                            f"FALLBACK: LINK LOST (no heartbeat for {hb_age:.1f} s) — "
                            f"still sending; {loss.summary}"
                        )
                    elif now - link_lost_since > self._link_timeout_s:
                        link.halt("link lost")
                        raise LinkLostError(
                            f"link lost for {now - link_lost_since:.0f} s and not back: the "
                            f"vehicle {loss.does}; rtlctl stopped sending; check the link"
                        )
                elif link_lost_since is not None and hb_age is not None and hb_age < LINK_BACK_S:
                    self._event(
                        f"FALLBACK: link back after {now - link_lost_since:.1f} s; "
                        f"vehicle still in {link.mode.value}"
                    )
                    link_lost_since = None

                # 5. critical battery → straight to landing (PX4 ignores the sticks then)
                if (
                    not self.critical_battery
                    and self._stage in (Stage.FLYING, Stage.ALIGNING)
                    and battery_critical(snap.battery_percent, crit_fraction)
                ):
                    self.critical_battery = True
                    link.guard_sticks(False)
                    self._event("FALLBACK: critical battery — landing now, as PX4 does")
                    self._enter(Phase.LAND, track, quiet=True)
                    self._align_alt_m = alt
                    pending = self._request_land(link)

                # 6. the phase machine (only while the vehicle follows rtlctl and is heard)
                if (
                    self._stage in (Stage.FLYING, Stage.OFFBOARD_DESCENT)
                    and link_lost_since is None
                ):
                    t_in = self._vclock(link) - phase_t0
                    progress = Progress(
                        distance_m=track.distance_to_home_m(position),
                        altitude_m=alt,
                        time_in_phase_s=t_in,
                        landed=landed,
                        in_fixed_wing=snap.vtol_state is VtolState.FW,
                        transitioning=snap.vtol_state
                        in (VtolState.TRANSITION_TO_FW, VtolState.TRANSITION_TO_MC),
                    )
                    nxt = next_phase(plan, self._phase, progress)
                    if nxt is not self._phase:
                        self._enter(nxt, track)
                        phase_t0 = self._vclock(link)
                        if nxt is Phase.TRANSITION:
                            pending = asyncio.create_task(vehicle.transition_to_multicopter())
                        elif nxt is Phase.LAND:
                            if plan.fixed_wing_return and plan.airframe is Airframe.FW:
                                pending = self._request_land(link)
                            else:
                                self._stage = Stage.ALIGNING
                                self._align_alt_m = alt
                    if self._stage is Stage.OFFBOARD_DESCENT and landed:
                        link.halt("touchdown")
                        self._enter(Phase.LANDED, track)
                        with contextlib.suppress(RtlctlError):
                            await asyncio.wait_for(vehicle.disarm(), ACTION_TIMEOUT_S)
                        return self._result("landed", position, track, started_wall, peak, path)
                    endless = (
                        plan.ending in (Ending.HOLD, Ending.CIRCLE)
                        and self._phase in (Phase.HOLD, Phase.CIRCLING)
                        and plan.params.land_delay_s < 0
                    )
                    if (
                        endless
                        and self._stop_when_holding_s is not None
                        and t_in >= self._stop_when_holding_s
                    ):
                        await self._hold_and_halt(link, "holding time over")
                        self._event("FALLBACK: holding time over; the vehicle is in Hold")
                        return self._result(
                            "circling" if self._phase is Phase.CIRCLING else "holding",
                            position,
                            track,
                            started_wall,
                            peak,
                            path,
                        )
                elif self._stage is Stage.ALIGNING:
                    d = track.distance_to_home_m(position)
                    v = snap.velocity_ned_m_s
                    speed = math.hypot(v[0], v[1]) if v is not None else 0.0
                    if d <= LAND_ALIGN_M and speed <= LAND_ALIGN_SPEED_M_S:
                        pending = self._request_land(link)

                # 7. the setpoint
                if not link.halted:
                    if self._stage is Stage.ALIGNING or self._stage is Stage.LANDING_REQUESTED:
                        sp = track.over_home(self._align_alt_m)
                    else:
                        sp = track.setpoint(self._phase, position)
                    link.send(sp)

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
            endless = self._phase in (Phase.HOLD, Phase.CIRCLING) and plan.params.land_delay_s < 0
            if (
                self._stage in (Stage.PRIMING, Stage.STARTING)
                and link.mode is not FlightMode.OFFBOARD
            ):
                link.halt("Ctrl-C")
                self._event("FALLBACK: stopped before Offboard engaged; the vehicle is as it was")
            elif not link.halted:
                await self._hold_and_halt(link, "Ctrl-C")
                self._event("FALLBACK: Ctrl-C — rtlctl switched the vehicle to Hold and stopped")
            if endless:
                return self._result(
                    "circling" if self._phase is Phase.CIRCLING else "holding",
                    position,
                    track,
                    started_wall,
                    peak,
                    path,
                )
            raise
        finally:
            if pending is not None and not pending.done():
                pending.cancel()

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

    def _watch_autopilot_landing(
        self,
        snap: Snapshot,
        landed: bool,
        track: Track,
        position: GeoPoint,
        started_wall: float,
        peak: float,
        path: float,
    ) -> FallbackResult | None:
        if landed or not snap.armed:
            self._stage = Stage.DONE
            self._enter(Phase.LANDED, track)
            return self._result("landed", position, track, started_wall, peak, path)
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

    def _result(
        self,
        ending: str,
        position: GeoPoint,
        track: Track,
        started_wall: float,
        peak: float,
        path: float,
    ) -> FallbackResult:
        n, e = ned_from(self.home.lat_deg, self.home.lon_deg, position.lat_deg, position.lon_deg)
        distance = math.hypot(n, e)
        duration = time.monotonic() - started_wall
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
            path_length_m=path,
            distance_from_home_m=distance,
            setpoints_sent=self.setpoints_sent,
            critical_battery=self.critical_battery,
            message=f"FALLBACK: {where}; peak {peak:.1f} m, {self.setpoints_sent} setpoints",
        )
