"""`rtlctl return` end to end: check, confirm, trigger, confirm the mode, then hand over to what
follows (rtlctl.flows.following: the plan, the fallback when the autopilot cannot, the watch).

The order is the safety argument. Everything that can refuse happens before the first command
(rtlctl.flows.trigger); nothing that only informs stands before it — not even its import: the
modules that draw, record and fly the fallback load while the trigger's acknowledgement is
awaited (issue 17).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from rtlctl.base.interrupts import interrupt_event
from rtlctl.base.preload import Preload
from rtlctl.flows.gather import facts_from_info
from rtlctl.flows.planreader import PlanReader
from rtlctl.flows.return_request import FallbackChoice as FallbackChoice
from rtlctl.flows.return_request import ReturnRequest as ReturnRequest
from rtlctl.flows.return_request import check_request as check_request
from rtlctl.flows.return_request import parse_fallback as parse_fallback
from rtlctl.flows.textfeed import TextFeed
from rtlctl.flows.trigger import (
    Confirm,
    Printer,
    ask,
    checked_state,
    refuse_unsafe_destination,
    trigger,
    vehicle_label,
)
from rtlctl.flows.trigger import plan_report as plan_report
from rtlctl.flows.trigger import start_of as start_of

if TYPE_CHECKING:
    from rtlctl.flows.watch import Output
    from rtlctl.vehicle import Vehicle

FOLLOWING = "rtlctl.flows.following"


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
    info, snap, stored = await checked_state(req, vehicle)
    facts = facts_from_info(info, snap)
    label = vehicle_label(facts, info.sysid)
    refuse_unsafe_destination(req, printer, snap, facts, stored)
    reader = PlanReader(req, vehicle, info, snap, facts, stored, label)
    await reader.gate_terrain(printer.note)
    if not req.yes:
        following = await Preload(FOLLOWING).module()  # a person reads the plan: no hurry
        await following.confirmed(req, reader, label, printer, confirm)
    with interrupt_event() as stop:
        # Subscribed before Return is sent, so PX4's first RTL message is shown too.
        feed = await TextFeed.open(vehicle)
        after: list[Preload] = []

        def on_sent() -> None:
            """Return is on its way: now the plan's values, and what draws and flies."""
            reader.start()
            after.append(Preload(FOLLOWING))

        try:
            sent_s = time.monotonic()
            use_fallback = req.fallback is FallbackChoice.FORCE
            reason = "--fallback force"
            if not use_fallback:
                reason = await trigger(vehicle, req, info.autopilot, on_sent)
                use_fallback = reason != ""
            values, report = await reader.planned(full=use_fallback)
            following = await (after[0] if after else Preload(FOLLOWING)).module()
            watching = following.Watching(output, stop, sent_s, feed)
            if use_fallback:
                return int(await following.fly_fallback(
                    req, reader, values, report, reason, printer, watching))
            native = following.native_context(reader, report)
            return int(await following.watch_native(
                req, vehicle, snap, report, native, printer, watching))
        finally:
            reader.cancel()
            await feed.aclose()
