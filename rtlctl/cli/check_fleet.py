"""`check --all`: run the checklist on the fleet and render per-vehicle blocks and one verdict."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

from rtlctl.base.errors import ExitCode, RtlctlError
from rtlctl.base.fleetrun import VehicleOutcome, most_serious
from rtlctl.base.selection import Selection, id_list
from rtlctl.checklist import CheckReport
from rtlctl.checklist.junit import junit_fleet_xml, write_junit
from rtlctl.checklist.model import Checklist
from rtlctl.checklist.render import step_line, verdict_line
from rtlctl.checklist.runner import Ask
from rtlctl.cli.runner import echo_lines
from rtlctl.flows.check_fleet import fleet_passed, run_checklist_fleet


def vehicle_block(sysid: int, report: CheckReport) -> list[str]:
    """The one-vehicle output, every line prefixed with [ID] (a step's message line too)."""
    v = report.vehicle
    lines = [f"{report.checklist} — {v.get('label')}, {v.get('type')}"]
    for r in report.results:
        lines.extend(step_line(r).split("\n"))
    lines.append(verdict_line(report))
    return [f"[{sysid}] {line}" for line in lines]


def fleet_verdict(checklist: str, outcomes: Sequence[VehicleOutcome[CheckReport]]) -> str:
    n = len(outcomes)
    if fleet_passed(outcomes):
        return f"PASS: {checklist}: all {n} vehicles passed"
    failed = [o.sysid for o in outcomes if o.value is not None and not o.value.passed]
    errors = [o for o in outcomes if o.error is not None]
    parts = []
    if failed:
        parts.append(f"sysid {id_list(failed)} failed")
    parts.extend(f"sysid {o.sysid} not checked ({o.error.message})" for o in errors if o.error)
    return f"FAIL: {checklist}: {'; '.join(parts)} (of {n} vehicles)"


async def check_fleet(
    cl: Checklist,
    selection: Selection,
    url: str,
    timeout_s: float,
    *,
    yes: bool,
    junit: str | None,
    as_json: bool,
    ask: Ask | None,
) -> int:
    from rtlctl.vehicle import connect_fleet

    def show(sysid: int, report: CheckReport) -> None:
        if not as_json:
            echo_lines(vehicle_block(sysid, report))

    async with connect_fleet(url, timeout_s, selection) as fleet:
        outcomes = await run_checklist_fleet(
            cl, fleet.vehicles, timeout_s=timeout_s, assume_yes=yes, ask=ask, on_report=show
        )
    reports = [(o.sysid, o.value) for o in outcomes if o.value is not None]
    if junit is not None:
        write_junit(junit, junit_fleet_xml(reports))
    verdict = fleet_verdict(cl.name, outcomes)
    if as_json:
        doc = {
            "checklist": cl.name,
            "status": "pass" if fleet_passed(outcomes) else "fail",
            "fleet": True,
            "message": verdict,
            "vehicles": [
                {"sysid": o.sysid, **o.value.as_json()} if o.value is not None else
                {"sysid": o.sysid, "status": "error", "exit_code": int(o.exit_code),
                 "message": o.error.message if o.error else ""}
                for o in outcomes
            ],
        }
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
        sys.stdout.flush()
    else:
        echo_lines([verdict])
    errors = [o.exit_code for o in outcomes if o.error is not None]
    if errors:
        error = RtlctlError(verdict)
        error.exit_code = most_serious([*errors, ExitCode.DIFFERS])
        raise error
    return 0 if fleet_passed(outcomes) else 1
