"""`rtlctl return` and `rtlctl watch` end to end: check, plan, confirm, trigger, confirm the mode,
hand over to the fallback when the autopilot cannot, watch.

The order is the safety argument. Everything that can refuse happens before the first command:
the vehicle must be connected, armed and in the air (PX4 accepts Return on the ground and then
does nothing, px4-reference.md §8) and have a 3D fix and home. An ACCEPTED ack does not mean the
vehicle is returning, so the mode is confirmed from HEARTBEAT before anything claims it is.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rtlctl.base import stopsignals
from rtlctl.base.errors import ExitCode, LinkLostError, RefusedError, RtlctlError
from rtlctl.base.snapshot import FlightMode, GeoPoint, Snapshot
from rtlctl.core.autopilots import Command, autopilot_for, require
from rtlctl.core.monitor import (
    LINK_LOST_AFTER_S,
    Monitor,
    MonitorConfig,
    Summary,
    deadline_for,
    distance_to,
)
from rtlctl.core.planning import PlanReport, Start, VehicleFacts, build_report, places_from_snapshot
from rtlctl.core.returnlogic import Ending, Plan, Rule, ned_from
from rtlctl.fallback import OffboardReturn
from rtlctl.fallback.setup import fallback_warnings, params_source
from rtlctl.flows.gather import (
    StoredPlaces,
    facts_from_info,
    read_plan_params,
    read_stored_places,
)
from rtlctl.flows.return_request import FallbackChoice as FallbackChoice
from rtlctl.flows.return_request import ReturnRequest as ReturnRequest
from rtlctl.flows.return_request import check_request as check_request
from rtlctl.flows.return_request import parse_fallback as parse_fallback
from rtlctl.flows.watch import (
    ENGAGE_WAIT_S,
    FlyingReturn,
    Output,
    TextFeed,
    choose_output,
    interrupt_event,
    wait_for_mode,
    watch,
)
from rtlctl.ui import dashboard
from rtlctl.ui.record import Recorder

if TYPE_CHECKING:
    from rtlctl.flows.terrain import TerrainCheck
    from rtlctl.vehicle import Vehicle, VehicleInfo

TELEMETRY_WAIT_S = 3.0  # MAVSDK asks for HOME_POSITION every 2 s until one arrives
# At most this long per download (rally points, mission) before Return is sent: enough for a
# healthy link (one round trip per item), short enough that a bad one does not delay Return.
PRESEND_READ_S = 3.0
_AIRFRAME_LABEL = {"mc": "multicopter", "fw": "fixed-wing", "vtol": "VTOL"}


# --------------------------------------------------------------------------- pure checks

# Every refusal says how to send Return anyway (issue 17 part 5): rtlctl refuses only what it
# knows to be useless or unsafe, and the crew keeps the last word.
ANYWAY_RC = ("to switch to Return anyway, use the RC mode switch or the autopilot's own "
             "ground station")


def return_refusal(snap: Snapshot) -> str | None:
    """Why Return must not be sent now, or None. Nothing is sent when this says no (exit 4)."""
    if not snap.connected:
        return "the vehicle is not connected; check the link and retry"
    if not snap.armed or snap.on_ground:
        state = "disarmed" if not snap.armed else "on the ground"
        return (
            f"the vehicle is {state}: PX4 accepts Return there and does nothing, so rtlctl does "
            f"not send it; take off first ({ANYWAY_RC})"
        )
    missing = []
    if snap.position is None or snap.gps_fix_type < 3:
        missing.append(f"a 3D GPS fix (it has {dashboard.gps_text(snap)})")
    if snap.home is None:
        missing.append("a home position")
    if missing:
        return (
            "Return needs GPS and a home position: the vehicle lacks "
            + " and ".join(missing)
            + f"; wait for the fix and for home to be set ({ANYWAY_RC})"
        )
    return None


def start_of(snap: Snapshot) -> Start:
    assert snap.position is not None and snap.home is not None
    north, east = ned_from(
        snap.home.lat_deg, snap.home.lon_deg, snap.position.lat_deg, snap.position.lon_deg
    )
    return Start(
        distance_m=distance_to(snap.home, snap.position),
        altitude_m=snap.alt_rel_m if snap.alt_rel_m is not None else 0.0,
        north_m=north,
        east_m=east,
    )


def vehicle_label(facts: VehicleFacts, sysid: int | None = None) -> str:
    parts = [_AIRFRAME_LABEL.get(facts.airframe.value, facts.airframe.value)]
    parts.append(facts.label)
    if sysid is not None:
        parts.append(f"system {sysid}")
    return " · ".join(parts)


# --------------------------------------------------------------------------- the fallback seam


def make_fallback(
    vehicle: Vehicle,
    plan: Plan,
    snap: Snapshot,
    values: dict[str, float],
    link_timeout_s: float,
    home: GeoPoint | None = None,
    stop_when_holding_s: float | None = None,
) -> FlyingReturn:
    """rtlctl's OffboardReturn for this plan, fed the parameters already read. `home`: where it
    flies to and lands (the destination PX4 would pick; default the vehicle's home)."""
    return OffboardReturn(
        vehicle,
        plan,
        home=home or snap.home,
        start=snap.position,
        params_source=params_source(values, plan.rule),
        vehicle_params=values,
        link_timeout_s=link_timeout_s,
        stop_when_holding_s=stop_when_holding_s,
    )


# --------------------------------------------------------------------------- shell


class Printer:
    """Where the pre-watch messages go: lines on stderr for people, JSON records on stdout."""

    def __init__(self, as_json: bool) -> None:
        self.as_json = as_json

    def note(self, text: str) -> None:
        if not self.as_json:
            sys.stderr.write(text + "\n")
            sys.stderr.flush()

    def record(self, record: dict[str, Any]) -> None:
        if self.as_json:
            sys.stdout.write(json.dumps(record, allow_nan=False) + "\n")
            sys.stdout.flush()


async def read_values(vehicle: Vehicle) -> dict[str, float]:
    """Every parameter as a number: the plan's and the fallback's (COM_RC_OVERRIDE,
    COM_OBL_RC_ACT, BAT_CRIT_THR...) in one list request; empty when the vehicle lists none."""
    try:
        params = await vehicle.get_all_params()
    except RtlctlError:
        return {}
    return {name: float(p.value) for name, p in params.items()}


def plan_report(
    snap: Snapshot,
    facts: VehicleFacts,
    values: dict[str, float],
    rule: Rule | None,
    stored: StoredPlaces | None = None,
) -> PlanReport:
    """The plan from `snap`, to the destination PX4 picks among home and `stored`."""
    places = None
    if stored is not None:
        places = places_from_snapshot(snap, stored.rally_points, stored.mission)
    return build_report(
        start=start_of(snap),
        facts=facts,
        airframe=facts.airframe,
        in_fixed_wing=facts.in_fixed_wing,
        vehicle_params=values,
        profile_params=None,
        rule_override=rule,
        places=places,
    )


async def read_destinations(
    vehicle: Vehicle, facts: VehicleFacts, snap: Snapshot | None, req: ReturnRequest
) -> tuple[StoredPlaces, int | None]:
    """RTL_TYPE and what it reads (rally points, mission), before anything is sent: the unsafe
    destinations of issue 10 item 7 must be found first, by the one fast reader (flows.gather).
    Bounded: Return is never held up long for this (a lost read is a note, not a refusal).
    `--rally FILE` (with `snap`'s home) replaces the vehicle's rally points."""
    stored = await read_stored_places(vehicle, facts.autopilot, req.timeout_s,
                                      limit_s=PRESEND_READ_S)
    if snap is not None:
        stored = with_rally_file(stored, snap, req)
    return stored, stored.rtl_type


def with_rally_file(stored: StoredPlaces, snap: Snapshot, req: ReturnRequest) -> StoredPlaces:
    """`--rally FILE` instead of the vehicle's rally points (an autopilot that cannot store
    them); the file's points from home need the vehicle's home."""
    if req.rally_file is None:
        return stored
    from dataclasses import replace

    from rtlctl.rally.validate import load_rally_points

    home = snap.home
    assert home is not None
    points = load_rally_points(req.rally_file, (home.lat_deg, home.lon_deg, home.alt_amsl_m))
    return replace(stored, rally_points=points)


def destination_hazard(
    snap: Snapshot,
    facts: VehicleFacts,
    rule: Rule | None,
    stored: StoredPlaces,
    rtl_type: int | None,
) -> str | None:
    """One line naming the destination PX4 cannot use (a rally point in frame 6, RTL_TYPE 2
    with no mission), or None."""
    if rtl_type is None:
        return None
    report = plan_report(snap, facts, {"RTL_TYPE": float(rtl_type)}, rule, stored)
    dest = report.destination
    return None if dest is None else dest.hazard


def destination_target(report: PlanReport, plan: Plan, snap: Snapshot) -> GeoPoint:
    """Where the watch measures to: the plan's destination (home when none)."""
    assert snap.home is not None
    dest = plan.destination
    if dest is None or dest.is_home or dest.hovers:
        return snap.home
    return dest.point


Confirm = Callable[[str], Awaitable[bool]]


async def ask(question: str) -> bool:
    import typer

    return bool(await asyncio.to_thread(typer.confirm, question, default=False, err=True))


async def run_return(
    req: ReturnRequest,
    vehicle: Vehicle,
    *,
    output: Output | None = None,
    confirm: Confirm = ask,
) -> int:
    """Everything after connecting. Returns the exit code; raises RtlctlError for refusals.

    The steps run in the safety argument's order: every refusal, then the question, then the
    trigger; only then the fallback (when the autopilot cannot return) and the watch."""
    printer = Printer(req.as_json)
    info, snap, stored = await _checked_state(req, vehicle)
    facts = facts_from_info(info, snap)
    label = vehicle_label(facts, info.sysid)
    _refuse_unsafe_destination(req, printer, snap, facts, stored)
    reader = _PlanReader(req, vehicle, info, snap, facts, stored, label)
    await reader.gate_terrain(printer.note)
    if not req.yes:
        await _confirmed(req, reader, label, printer, confirm)
    with interrupt_event() as stop:
        # Subscribed before Return is sent, so PX4's first RTL message is shown too.
        feed = await TextFeed.open(vehicle)
        try:
            sent_s = time.monotonic()
            use_fallback = req.fallback is FallbackChoice.FORCE
            reason = "--fallback force"
            if not use_fallback:
                reason = await _trigger(vehicle, req, info.autopilot, reader.start)
                use_fallback = reason != ""
            values, report, native = await reader.planned(full=use_fallback)
            watching = _Watching(output, stop, sent_s, feed)
            if use_fallback:
                return await _fly_fallback(req, reader, values, report, reason, printer, watching)
            return await _watch_native(req, vehicle, snap, report, native, printer, watching)
        finally:
            reader.cancel()
            await feed.aclose()


def _refuse_unsafe_destination(
    req: ReturnRequest, printer: Printer, snap: Snapshot, facts: VehicleFacts,
    stored: StoredPlaces,
) -> None:
    """A destination PX4 cannot use refuses Return (exit 4, nothing sent) unless the crew
    chose otherwise: rtlctl's fallback flies instead, or Return is sent anyway. A destination
    that could not be checked is only a note: it must not hold up Return."""
    for note in stored.notes:
        printer.note(f"warning: {note}")
    hazard = destination_hazard(snap, facts, req.rule, stored, stored.rtl_type)
    if hazard is None:
        return
    if req.fallback is FallbackChoice.FORCE:
        printer.note(f"warning: {hazard}; rtlctl's fallback flies instead (--fallback force)")
    elif req.accept_unsafe_destination:
        printer.note(f"warning: {hazard}; sending Return anyway (--accept-unsafe-destination)")
    else:
        raise RefusedError(
            f"Return not sent: {hazard}; to send it anyway add --accept-unsafe-destination, "
            "or let rtlctl fly the return with --fallback force"
        )


class _PlanReader:
    """The plan's parameters, read once and as late as the request allows.

    With --yes nothing the plan adds is read before the trigger (issue 17): its parameters
    are read by name after it, the fallback's whole list only when the fallback flies. The
    plan still starts from `snap`, the state in which Return was decided."""

    def __init__(
        self, req: ReturnRequest, vehicle: Vehicle, info: VehicleInfo, snap: Snapshot,
        facts: VehicleFacts, stored: StoredPlaces, label: str,
    ) -> None:
        self.req, self.vehicle, self.info, self.snap = req, vehicle, info, snap
        self.facts, self.stored, self.label = facts, stored, label
        self.terrain: TerrainCheck | None = None
        self._values: asyncio.Task[dict[str, float]] | None = None

    def start(self) -> None:
        """Start the read (once); `_trigger` calls it as soon as Return is on its way."""
        if self._values is None:
            self._values = asyncio.create_task(
                read_plan_values(self.vehicle, self.info, self.req.timeout_s))

    async def gate_terrain(self, note: Callable[[str], None]) -> None:
        """--terrain: the gate needs the return altitude, so this one reads before sending."""
        if self.req.terrain is None:
            return
        from rtlctl.flows.terrain import terrain_gate

        self.start()
        assert self._values is not None
        report = plan_report(self.snap, self.facts, await self._values, self.req.rule,
                             self.stored)
        self.terrain = terrain_gate(report, self.req.terrain, self.req.terrain_margin_m,
                                    self.req.accept_terrain, note)

    async def planned(
        self, full: bool = False
    ) -> tuple[dict[str, float], PlanReport, dashboard.Context]:
        """The values, the plan report and the native dashboard context; `full` adds the
        fallback's whole parameter list."""
        self.start()
        assert self._values is not None
        values = await self._values
        if full:
            values = {**values, **await read_values(self.vehicle)}
        report = plan_report(self.snap, self.facts, values, self.req.rule, self.stored)
        ctx = dashboard.Context(report.plan, self.label, report.rule_choice.source)
        return values, report, _with_ground(ctx, self.terrain)

    def cancel(self) -> None:
        if self._values is not None and not self._values.done():
            self._values.cancel()


async def _confirmed(
    req: ReturnRequest, reader: _PlanReader, label: str, printer: Printer, confirm: Confirm
) -> None:
    """The crew sees the plan and says yes; no raises RefusedError with nothing sent."""
    _, _, native = await reader.planned()
    for line in dashboard.plan_lines(native)[1:]:
        printer.note(line)
    question = (
        f"Fly the return from rtlctl (offboard) on {label} now?"
        if req.fallback is FallbackChoice.FORCE
        else f"Send Return to {label} now?"
    )
    if not await confirm(question):
        raise RefusedError("Return not confirmed: nothing was sent to the vehicle")


@dataclass(frozen=True)
class _Watching:
    """What the watch after the trigger shares, whichever flies the return."""

    output: Output | None
    stop: asyncio.Event
    start_s: float
    feed: TextFeed


async def _fly_fallback(
    req: ReturnRequest, reader: _PlanReader, values: dict[str, float], report: PlanReport,
    reason: str, printer: Printer, watching: _Watching,
) -> int:
    """The autopilot cannot return (or --fallback force): rtlctl flies the fallback plan
    through Offboard, to where PX4's Return would have gone, and watches it."""
    info, snap, vehicle = reader.info, reader.snap, reader.vehicle
    require(info, Command.FALLBACK)
    plan = report.fallback_plan
    ctx = _with_ground(dashboard.Context(
        plan,
        reader.label,
        report.fallback_rule_choice.source,
        fallback=True,
        fallback_reason=reason,
    ), reader.terrain)
    printer.note(f"offboard fallback: {reason}")
    target = destination_target(report, plan, snap)
    if plan.destination is not None and not plan.returns_home:
        printer.note(
            f"the fallback flies to {plan.destination.label}, where PX4's Return "
            f"would go: {plan.destination.reason}"
        )
    warnings = fallback_warnings(values, plan.rule)
    for warning in warnings:
        printer.note(warning)
    fallback = make_fallback(
        vehicle, plan, vehicle.snapshot(), values, req.timeout_s, home=target,
        stop_when_holding_s=req.fallback_hold_s,
    )
    return await _watch_and_report(
        req,
        vehicle,
        ctx,
        target,
        real_home=snap.home,
        texts=warnings,
        fallback=fallback,
        output=watching.output,
        stop=watching.stop,
        start_s=watching.start_s,
        feed=watching.feed,
    )


async def _watch_native(
    req: ReturnRequest, vehicle: Vehicle, snap: Snapshot, report: PlanReport,
    native: dashboard.Context, printer: Printer, watching: _Watching,
) -> int:
    """The autopilot's own Return engaged: watch it, or (without --watch) say what it does."""
    if not req.watch:
        engaged = dashboard.plan_record(native) | {"event": "engaged"}
        printer.record(engaged)
        for line in dashboard.plan_lines(native):
            printer.note(line)
        printer.note("not watching: `rtlctl watch` follows the return")
        return 0
    return await _watch_and_report(
        req,
        vehicle,
        native,
        destination_target(report, native.plan, snap),
        real_home=snap.home,
        output=watching.output,
        stop=watching.stop,
        start_s=watching.start_s,
        feed=watching.feed,
    )


def _with_ground(ctx: dashboard.Context, terrain: TerrainCheck | None) -> dashboard.Context:
    if terrain is None:
        return ctx
    from rtlctl.flows.terrain import with_ground

    return with_ground(ctx, terrain)


async def _checked_state(
    req: ReturnRequest, vehicle: Vehicle
) -> tuple[VehicleInfo, Snapshot, StoredPlaces]:
    """Identity, state and stored destinations, read side by side (all are reads), then the
    refusals that need only the state. Raises RefusedError (nothing sent) for those."""
    telemetry = asyncio.create_task(
        vehicle.wait_for_telemetry(min(req.timeout_s, TELEMETRY_WAIT_S), to_refuse=True))
    places: asyncio.Task[tuple[StoredPlaces, int | None]] | None = None
    try:
        # Which autopilot this is comes with the HEARTBEAT connect waited for: the reads start
        # on it, beside the wait for AUTOPILOT_VERSION (the release) and the telemetry.
        early = await vehicle.info(wait_s=0.0)
        require(early, Command.FALLBACK if req.fallback is FallbackChoice.FORCE else Command.RETURN)
        places = asyncio.create_task(read_destinations(vehicle, facts_from_info(early), None, req))
        info = await vehicle.info()
        await telemetry
        snap: Snapshot = vehicle.snapshot()
        why = return_refusal(snap)
        if why is not None:
            raise RefusedError(f"Return not sent: {why}")
        stored, _ = await places
    except BaseException:
        for task in (telemetry, places):
            if task is not None and not task.done():
                task.cancel()
                with contextlib.suppress(BaseException):
                    await task
        raise
    return info, snap, with_rally_file(stored, snap, req)


async def read_plan_values(
    vehicle: Vehicle, info: VehicleInfo, timeout_s: float
) -> dict[str, float]:
    """The plan's parameters by name (one pipelined burst); empty when they cannot be read."""
    try:
        return await read_plan_params(vehicle, info, timeout_s, complete=False)
    except RtlctlError:
        return {}


SENT_HEAD_START_S = 0.02  # the Return command leaves before the plan's reads queue behind it
HEARTBEAT_ASK_S = 0.25  # the mode change is asked for, not waited for at PX4's 1 Hz


async def _confirm_return(vehicle: Vehicle) -> Snapshot | None:
    """The first snapshot in Return within ENGAGE_WAIT_S. The HEARTBEAT that says so is asked
    for (REQUEST_MESSAGE) every HEARTBEAT_ASK_S instead of awaited at PX4's 1 Hz, so that the
    dashboard starts within a round trip of the mode change (issue 17 part 7)."""
    ask = getattr(vehicle, "ask_heartbeat", None)
    deadline = time.monotonic() + ENGAGE_WAIT_S
    while True:
        if ask is not None:
            ask()
        left = deadline - time.monotonic()
        snap = await wait_for_mode(vehicle, frozenset({FlightMode.RETURN}),
                                   max(0.0, min(HEARTBEAT_ASK_S, left)))
        if snap is not None or left <= HEARTBEAT_ASK_S:
            return snap


NO_SUCH_MODE_WAIT_S = 1.5  # how long the "No such mode" STATUSTEXT may trail the FAILED ack


async def _says_no_such_mode(vehicle: Vehicle, custom_mode: int, wait_s: float) -> bool:
    """ArduPilot answers a mode it was built without with FAILED (as for any other refusal) and
    the STATUSTEXT "No such mode N": that text is the only sign Return does not exist there."""
    wanted = f"no such mode {custom_mode}"
    texts = vehicle.status_texts(backlog=True)
    deadline = time.monotonic() + wait_s
    try:
        while (left_s := deadline - time.monotonic()) > 0:
            try:
                text = await asyncio.wait_for(anext(texts), left_s)
            except (TimeoutError, StopAsyncIteration):
                return False
            if text.strip().lower() == wanted:
                return True
        return False
    finally:
        await texts.aclose()


async def _trigger(vehicle: Vehicle, req: ReturnRequest, autopilot_name: str = "",
                   on_sent: Callable[[], object] | None = None) -> str:
    """Send Return and confirm the mode. '' when engaged; else why the fallback should fly.
    `on_sent` runs once the command is on its way (SENT_HEAD_START_S after handing it to
    MAVSDK), beside the wait for its acknowledgement and the mode."""
    sending = asyncio.ensure_future(vehicle.return_to_launch())
    try:
        if on_sent is not None:
            await asyncio.wait({sending}, timeout=SENT_HEAD_START_S)
            on_sent()
        await sending
    except RefusedError as exc:
        result = getattr(exc, "result", "")
        family = autopilot_for(autopilot_name)
        number = family.return_custom_mode if family is not None else None
        if (result == "FAILED" and number is not None and req.fallback is not FallbackChoice.FORCE
                and await _says_no_such_mode(vehicle, number, NO_SUCH_MODE_WAIT_S)):
            name = family.return_mode_name if family is not None else "Return"
            if req.fallback is FallbackChoice.AUTO:
                return f"the autopilot has no {name} (it said 'No such mode {number}')"
            raise RefusedError(
                f"{exc.message} The autopilot has no {name} ('No such mode {number}'); "
                "--fallback auto lets rtlctl fly it"
            ) from None
        if result == "UNSUPPORTED" and req.fallback is FallbackChoice.AUTO:
            return "the autopilot has no Return (UNSUPPORTED)"
        if req.fallback is FallbackChoice.NEVER and result == "UNSUPPORTED":
            raise RefusedError(
                f"{exc.message} The autopilot lacks Return; --fallback auto lets rtlctl fly it"
            ) from None
        raise
    snap = await _confirm_return(vehicle)
    if snap is not None:
        return ""
    mode = vehicle.snapshot().flight_mode.value
    if req.fallback is FallbackChoice.AUTO:
        return f"Return was accepted but the mode stayed {mode} for {ENGAGE_WAIT_S:g} s"
    raise RefusedError(
        f"Return was accepted but the vehicle stayed in {mode} for {ENGAGE_WAIT_S:g} s (it did "
        "not engage); check its messages, or allow the offboard fallback with --fallback auto"
    )


async def _watch_and_report(
    req: ReturnRequest,
    vehicle: Vehicle,
    ctx: dashboard.Context,
    home: GeoPoint,
    *,
    real_home: GeoPoint | None = None,
    fallback: FlyingReturn | None = None,
    output: Output | None = None,
    stop: asyncio.Event | None = None,
    start_s: float | None = None,
    texts: Sequence[str] = (),
    feed: TextFeed | None = None,
) -> int:
    """`start_s`: when Return was sent (durations count from there), else now."""
    if start_s is None:
        start_s = time.monotonic()
    endless = ctx.plan.ending is not Ending.LAND
    config = MonitorConfig(
        plan=ctx.plan,
        home=home,
        real_home=real_home,
        link_timeout_s=req.timeout_s,
        # rtlctl flying a hold that never ends stays in control until Ctrl-C (issue 5)
        deadline_s=None if fallback is not None and endless else deadline_for(ctx.plan),
        fallback=fallback is not None,
        attached=ctx.attached,
        terrain=ctx.terrain,
    )
    monitor = Monitor(config, start_s)
    for text in texts:
        monitor.add_text(text, start_s)
    out = output or choose_output(req.as_json)
    recorder = Recorder(req.record) if req.record is not None else None
    try:
        summary = await watch(
            vehicle,
            monitor,
            ctx,
            out,
            recorder=recorder,
            fallback=fallback,
            stop=stop,
            feed=feed,
        )
    finally:
        if recorder is not None:
            recorder.close()
    return _finish(summary)


def _finish(summary: Summary) -> int:
    """The exit code the summary states (watch() folded the recording into it)."""
    code = summary.outcome.code
    if code is not ExitCode.OK:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.write(f"rtlctl: {summary.outcome.reason}\n")
            sys.stderr.flush()
    return int(code)


async def run_watch(req: ReturnRequest, vehicle: Vehicle, *, output: Output | None = None) -> int:
    """Attach to a flight: follow a return under way, or wait for one to start (the texts are
    subscribed first, so the autopilot's first RTL message is not missed)."""
    printer = Printer(req.as_json)
    info = await vehicle.info()
    require(info, Command.WATCH)
    await vehicle.wait_for_telemetry(min(req.timeout_s, TELEMETRY_WAIT_S))
    with interrupt_event() as stop:
        feed = await TextFeed.open(vehicle)
        try:
            return await _attach(req, vehicle, info, stop, feed, printer, output)
        finally:
            await feed.aclose()


async def _attach(
    req: ReturnRequest,
    vehicle: Vehicle,
    info: VehicleInfo,
    stop: asyncio.Event,
    feed: TextFeed,
    printer: Printer,
    output: Output | None,
) -> int:
    snap = vehicle.snapshot()
    attached = snap.flight_mode is FlightMode.RETURN
    if not attached:
        printer.note(
            f"waiting for the vehicle to enter Return (mode {snap.flight_mode.value}); "
            "Ctrl-C stops waiting"
        )
        returning = await _wait_return(vehicle, req.timeout_s, stop)
        if returning is None:
            printer.note(stopsignals.said("stopped waiting (Ctrl-C); nothing was sent"))
            return int(stopsignals.code())
        snap = returning
    if snap.position is None or snap.home is None:
        raise RefusedError(
            "cannot follow the return: the vehicle reports no position or home; wait for "
            "GPS and home, then run `rtlctl watch` again"
        )
    facts = facts_from_info(info, snap)
    stored, _rtl_type = await read_destinations(vehicle, facts, snap, req)
    report = plan_report(snap, facts, await read_values(vehicle), req.rule, stored)
    label = vehicle_label(facts, info.sysid)
    ctx = dashboard.Context(report.plan, label, report.rule_choice.source, attached=attached)
    if req.terrain is not None:
        from rtlctl.flows.terrain import check_for_flight, with_ground

        ctx = with_ground(ctx, check_for_flight(report, req.terrain, req.terrain_margin_m))
    target = destination_target(report, report.plan, snap)
    return await _watch_and_report(
        req, vehicle, ctx, target, real_home=snap.home, output=output, stop=stop, feed=feed
    )


async def _wait_return(
    vehicle: Vehicle, link_timeout_s: float, stop: asyncio.Event
) -> Snapshot | None:
    while not stop.is_set():
        snap: Snapshot = vehicle.snapshot()
        if snap.flight_mode is FlightMode.RETURN and snap.position is not None:
            return snap
        age = snap.heartbeat_age_s
        if age is not None and age > max(link_timeout_s, LINK_LOST_AFTER_S):
            raise LinkLostError(
                f"link lost for {age:.0f} s while waiting for Return; check the link and retry"
            )
        await asyncio.sleep(0.1)
    return None
