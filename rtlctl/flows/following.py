"""After Return is sent: the plan shown, the fallback flown when the autopilot cannot, the watch;
and `rtlctl watch`, which attaches to a return under way.

Everything here only informs, or flies the fallback once the autopilot's own Return was
refused: `rtlctl return` loads it (rich, the monitor, the dashboard, the recorder, the
fallback) while the trigger's acknowledgement is awaited (rtlctl.flows.returning), never before
Return is on its way.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from rtlctl.base import stopsignals
from rtlctl.base.errors import ExitCode, LinkLostError, RefusedError
from rtlctl.base.interrupts import interrupt_event
from rtlctl.base.snapshot import FlightMode, GeoPoint, Snapshot
from rtlctl.core.autopilots import Command, require
from rtlctl.core.monitor import LINK_LOST_AFTER_S, Monitor, MonitorConfig, Summary, deadline_for
from rtlctl.core.planning import PlanReport
from rtlctl.core.returnlogic import Ending, Plan
from rtlctl.fallback import OffboardReturn
from rtlctl.fallback.setup import fallback_warnings, params_source
from rtlctl.flows.gather import facts_from_info
from rtlctl.flows.planreader import PlanReader, read_values
from rtlctl.flows.return_request import FallbackChoice, ReturnRequest
from rtlctl.flows.textfeed import TextFeed
from rtlctl.flows.trigger import (
    TELEMETRY_WAIT_S,
    Confirm,
    Printer,
    plan_report,
    read_destinations,
    vehicle_label,
)
from rtlctl.flows.watch import FlyingReturn, Output, choose_output, watch
from rtlctl.ui import dashboard
from rtlctl.ui.record import Recorder

if TYPE_CHECKING:
    from rtlctl.flows.terrain import TerrainCheck
    from rtlctl.vehicle import Vehicle, VehicleInfo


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



def destination_target(report: PlanReport, plan: Plan, snap: Snapshot) -> GeoPoint:
    """Where the watch measures to: the plan's destination (home when none)."""
    assert snap.home is not None
    dest = plan.destination
    if dest is None or dest.is_home or dest.hovers:
        return snap.home
    return dest.point



def native_context(reader: PlanReader, report: PlanReport) -> dashboard.Context:
    """The dashboard's context for the autopilot's own Return (with the ground, --terrain)."""
    ctx = dashboard.Context(report.plan, reader.label, report.rule_choice.source)
    return _grounded(ctx, reader.terrain)


async def confirmed(
    req: ReturnRequest, reader: PlanReader, label: str, printer: Printer, confirm: Confirm
) -> None:
    """The crew sees the plan and says yes; no raises RefusedError with nothing sent."""
    _, report = await reader.planned()
    native = native_context(reader, report)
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
class Watching:
    """What the watch after the trigger shares, whichever flies the return."""

    output: Output | None
    stop: asyncio.Event
    start_s: float
    feed: TextFeed


async def fly_fallback(
    req: ReturnRequest, reader: PlanReader, values: dict[str, float], report: PlanReport,
    reason: str, printer: Printer, watching: Watching,
) -> int:
    """The autopilot cannot return (or --fallback force): rtlctl flies the fallback plan
    through Offboard, to where PX4's Return would have gone, and watches it."""
    info, snap, vehicle = reader.info, reader.snap, reader.vehicle
    require(info, Command.FALLBACK)
    plan = report.fallback_plan
    ctx = _grounded(dashboard.Context(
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
    return await watch_and_report(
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


async def watch_native(
    req: ReturnRequest, vehicle: Vehicle, snap: Snapshot, report: PlanReport,
    native: dashboard.Context, printer: Printer, watching: Watching,
) -> int:
    """The autopilot's own Return engaged: watch it, or (without --watch) say what it does."""
    if not req.watch:
        engaged = dashboard.plan_record(native) | {"event": "engaged"}
        printer.record(engaged)
        for line in dashboard.plan_lines(native):
            printer.note(line)
        printer.note("not watching: `rtlctl watch` follows the return")
        return 0
    return await watch_and_report(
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


def _grounded(ctx: dashboard.Context, terrain: TerrainCheck | None) -> dashboard.Context:
    if terrain is None:
        return ctx
    from rtlctl.flows.terrain import with_ground

    return with_ground(ctx, terrain)



async def watch_and_report(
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
    return await watch_and_report(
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
