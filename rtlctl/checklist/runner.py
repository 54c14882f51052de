"""Runs a checklist's steps in order against a `Probe` and collects a `CheckReport`.

The vehicle is reached only through `Probe`, which reads and never writes — except
`apply_profile`, called only for a `params` step that says `apply: true`. That keeps the promise
"a checklist never changes the vehicle" in one visible place, and lets the runner be tested
with an in-memory probe.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from rtlctl.base.errors import RtlctlError
from rtlctl.base.snapshot import Snapshot
from rtlctl.base.waypoints import Mission, RallyPoint
from rtlctl.checklist.model import (
    ArmedStep,
    BatteryStep,
    Checklist,
    ConfirmStep,
    DestinationStep,
    GpsStep,
    HomeStep,
    LinkStep,
    ModeStep,
    ParamsStep,
    ReturnAltitudeStep,
    ReturnAvailableStep,
    Step,
    TerrainClearanceStep,
    WaitStep,
)
from rtlctl.checklist.params_check import ParamRow, check_params
from rtlctl.checklist.result import CheckReport, Outcome, Status, StepResult, outcome
from rtlctl.checklist.return_checks import (
    ReturnSupport,
    check_destination,
    check_return_altitude,
    check_return_available,
)
from rtlctl.checklist.state_checks import (
    check_armed,
    check_battery,
    check_gps,
    check_home,
    check_link,
    check_mode,
)
from rtlctl.checklist.terrain_check import check_terrain_clearance
from rtlctl.core.planning import PlanReport, VehicleFacts, report_from_offset, report_from_snapshot
from rtlctl.core.returnlogic import Rule


class Probe(Protocol):
    """Read access to one vehicle (plus the one explicit write, `apply_profile`)."""

    def snapshot(self) -> Snapshot: ...

    async def facts(self) -> VehicleFacts: ...

    async def return_support(self) -> ReturnSupport: ...

    async def plan_params(self) -> dict[str, float]:
        """The parameters a plan reads, as the vehicle holds them (names it lacks are absent)."""
        ...

    async def compare_profile(self, profile: Path) -> list[ParamRow]: ...

    async def stored_places(self) -> tuple[tuple[RallyPoint, ...], Mission | None]:
        """The rally points and mission RTL_TYPE reads (read-only downloads)."""
        ...

    async def apply_profile(self, profile: Path) -> str:
        """All-or-nothing upload; returns a one-line summary, raises RtlctlError if refused."""
        ...


Ask = Callable[[str], Awaitable[bool]]


@dataclass
class RunOptions:
    assume_yes: bool = False
    ask: Ask | None = None  # None: no terminal to ask on
    on_result: Callable[[StepResult], None] | None = None  # live output as each step ends
    sleep: Callable[[float], Awaitable[None]] = field(default=asyncio.sleep)
    clock: Callable[[], float] = field(default=time.monotonic)


async def evaluate(step: Step, probe: Probe) -> Outcome:
    """One measurable step, now. Wait, confirm and params are handled by the runner."""
    if isinstance(step, GpsStep):
        return check_gps(step, probe.snapshot())
    if isinstance(step, HomeStep):
        return check_home(step, probe.snapshot())
    if isinstance(step, BatteryStep):
        return check_battery(step, probe.snapshot())
    if isinstance(step, LinkStep):
        return check_link(step, probe.snapshot())
    if isinstance(step, ModeStep):
        return check_mode(step, probe.snapshot())
    if isinstance(step, ArmedStep):
        return check_armed(step, probe.snapshot())
    if isinstance(step, ReturnAvailableStep):
        snap = probe.snapshot()
        hazard = None
        try:
            report = await _destination_report(probe, None, None)
            hazard = None if report is None or report.destination is None else (
                report.destination.hazard
            )
        except RtlctlError:
            hazard = None  # no position or home: the step says so itself
        return check_return_available(step, await probe.return_support(), snap, hazard)
    if isinstance(step, DestinationStep):
        try:
            report = await _destination_report(probe, step.start_offset, step.rule)
        except RtlctlError as exc:
            return check_destination(step, None, exc.message)
        return check_destination(step, report)
    if isinstance(step, TerrainClearanceStep):
        try:
            report = await _destination_report(probe, step.start_offset, step.rule)
        except RtlctlError as exc:
            return check_terrain_clearance(step, None, exc.message)
        return check_terrain_clearance(step, report)
    if isinstance(step, ReturnAltitudeStep):
        snap = probe.snapshot()
        facts = await probe.facts()
        params = await probe.plan_params()
        try:
            if step.start_offset is not None:
                report = report_from_offset(
                    step.start_offset, facts, params, rule_override=step.rule
                )
            else:
                report = report_from_snapshot(snap, facts, params, rule_override=step.rule)
        except RtlctlError as exc:
            return check_return_altitude(step, None, exc.message)
        return check_return_altitude(step, report)
    raise TypeError(f"not a measurable step: {step!r}")  # the loader never builds one


async def _destination_report(
    probe: Probe, start_offset: tuple[float, float, float] | None, rule: Rule | None
) -> PlanReport | None:
    """The plan to the destination PX4 picks, from here or from `start_offset`."""
    snap = probe.snapshot()
    facts = await probe.facts()
    params = await probe.plan_params()
    rally, mission = await probe.stored_places()
    if start_offset is not None:
        if snap.home is None:
            return None
        return report_from_offset(
            start_offset, facts, params, rule_override=rule, home=snap.home,
            rally_points=rally, mission=mission,
        )
    return report_from_snapshot(
        snap, facts, params, rule_override=rule, rally_points=rally, mission=mission
    )


async def _params(step: ParamsStep, probe: Probe) -> Outcome:
    applied = ""
    if step.apply:
        applied = await probe.apply_profile(step.profile)
    rows = await probe.compare_profile(step.profile)
    return check_params(step, rows, applied_message=applied)


async def _confirm(step: ConfirmStep, options: RunOptions) -> Outcome:
    exp = {"answer": "yes"}
    if options.assume_yes:
        return outcome(
            [],
            {"answer": "yes (--yes)"},
            exp,
            "yes (--yes)",
            "yes",
            ok_message="confirmed by --yes",
        )
    if options.ask is None:
        return outcome(
            [f"cannot ask {step.question!r}: no terminal; run it in a terminal or pass --yes"],
            {"answer": None},
            exp,
            "not asked",
            "yes",
        )
    answer = await options.ask(step.question)
    word = "yes" if answer else "no"
    return outcome(
        [] if answer else [f"the operator answered no to {step.question!r}"],
        {"answer": word},
        exp,
        word,
        "yes",
        ok_message="confirmed by the operator",
    )


async def _wait(step: WaitStep, probe: Probe, options: RunOptions) -> Outcome:
    if step.until is None:
        seconds = step.seconds or 0.0
        await options.sleep(seconds)
        return outcome(
            [],
            {"waited_s": seconds},
            {"seconds": seconds},
            f"waited {seconds:g} s",
            f"{seconds:g} s",
            ok_message=f"waited {seconds:g} s",
        )
    start = options.clock()
    deadline = start + step.timeout_s
    while True:
        out = await evaluate(step.until, probe)
        waited = options.clock() - start
        if out.status.ok:
            return Outcome(
                Status.PASS,
                {**out.measured, "waited_s": round(waited, 2)},
                {**out.expected, "timeout_s": step.timeout_s},
                f"{out.measured_text} after {waited:.1f} s",
                f"{step.until.type}: {out.expected_text} within {step.timeout_s:g} s",
                f"{step.until.type} held after {waited:.1f} s",
            )
        if options.clock() >= deadline:
            return Outcome(
                Status.FAIL,
                {**out.measured, "waited_s": round(waited, 2)},
                {**out.expected, "timeout_s": step.timeout_s},
                out.measured_text,
                f"{step.until.type}: {out.expected_text} within {step.timeout_s:g} s",
                f"still not after {step.timeout_s:g} s: {out.message}",
            )
        await options.sleep(min(step.poll_s, max(0.0, deadline - options.clock())))


async def run_step(step: Step, probe: Probe, options: RunOptions) -> Outcome:
    try:
        if isinstance(step, WaitStep):
            return await _wait(step, probe, options)
        if isinstance(step, ConfirmStep):
            return await _confirm(step, options)
        if isinstance(step, ParamsStep):
            return await _params(step, probe)
        return await evaluate(step, probe)
    except RtlctlError as exc:
        return outcome([exc.message], {}, {}, "—", "—")


def _facts_json(facts: VehicleFacts | None) -> dict[str, Any]:
    if facts is None:
        return {}
    return {
        "autopilot": facts.autopilot,
        "release": facts.release_text,
        "airframe": facts.airframe.value,
        "firmware": facts.label,
    }


async def run_checklist(checklist: Checklist, probe: Probe, options: RunOptions) -> CheckReport:
    started = options.clock()
    results: list[StepResult] = []
    failed_at: int | None = None
    for index, step in enumerate(checklist.steps, start=1):
        if failed_at is not None:
            result = StepResult.of(
                index,
                step,
                Outcome(
                    Status.SKIPPED,
                    {},
                    {},
                    "—",
                    "—",
                    f"not run: step {failed_at} failed and the checklist has stop_on_fail",
                ),
            )
        else:
            t0 = options.clock()
            out = await run_step(step, probe, options)
            result = StepResult.of(index, step, out, options.clock() - t0)
            if out.status is Status.FAIL and checklist.stop_on_fail:
                failed_at = index
        results.append(result)
        if options.on_result is not None:
            options.on_result(result)
    try:
        facts: VehicleFacts | None = await probe.facts()
    except RtlctlError:
        facts = None
    return CheckReport(
        checklist.name,
        str(checklist.path),
        tuple(results),
        _facts_json(facts),
        options.clock() - started,
    )
