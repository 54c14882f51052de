"""What set-params, get-params and diff print, shared by the one-vehicle and fleet commands:
the JSON documents and the rich tables."""

from __future__ import annotations

import json
import sys
from typing import TYPE_CHECKING, Any

from rtlctl.base.errors import ExitCode, RtlctlError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from rtlctl.params.session import Context
    from rtlctl.params.upload import Plan, UploadReport
    from rtlctl.vehicle import VehicleInfo

SCHEMA_VERSION = 1


def vehicle_json(url: str, info: VehicleInfo | None) -> dict[str, Any] | None:
    if info is None:
        return None
    return {"connect": url, "sysid": info.sysid, "type": info.vehicle_type,
            "autopilot": info.autopilot, "release": info.release}


def print_json(doc: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    sys.stdout.flush()


def warn(lines: list[str], console: Console) -> None:
    for w in lines:
        console.print(f"warning: {w}", highlight=False, markup=False, soft_wrap=True)


def plan_table(plan: Plan, title: str) -> Table:
    from rich.table import Table

    from rtlctl.params.validate import format_value

    table = Table(title=title, title_justify="left")
    for col in ("parameter", "current", "", "new", "unit", "note"):
        table.add_column(col, justify="right" if col in ("current", "new") else "left")
    for r in plan.rows:
        note = {"write": "change", "keep": "already set", "skip": "not on this autopilot"}[r.action]
        table.add_row(r.name, format_value(r.type, r.old), "→", format_value(r.type, r.new),
                      r.unit, note)
    return table


def report_table(report: UploadReport) -> Table:
    from rich.table import Table

    from rtlctl.params.validate import format_value

    table = Table(title_justify="left")
    for col in ("parameter", "old", "new", "now", "unit", "outcome"):
        table.add_column(col, justify="right" if col in ("old", "new", "now") else "left")
    for r in report.rows:
        table.add_row(r.name, format_value(r.type, r.old), format_value(r.type, r.new),
                      format_value(r.type, r.final), r.unit, r.outcome.value)
    return table


def set_json(url: str, ctx: Context, report: UploadReport | None,
              error: RtlctlError | None) -> dict[str, Any]:
    from rtlctl.params.upload import Outcome
    from rtlctl.params.validate import format_value

    if report is not None:
        return {
            "schema": SCHEMA_VERSION, "command": "set-params", "ok": report.ok,
            "exit_code": int(report.exit_code), "result": report.result.value,
            "message": report.message, "vehicle": vehicle_json(url, ctx.info),
            "warnings": report.warnings, "elapsed_s": round(report.elapsed_s, 4),
            "params": [r.as_json() for r in report.rows],
        }
    assert error is not None
    # Stopped before writing anything: every parameter is at its old value (or unknown old).
    params: list[dict[str, Any]] = []
    if ctx.plan is not None:
        for p in ctx.plan.rows:
            old = None if p.old is None else json.loads(format_value(p.type, p.old))
            params.append({"name": p.name, "type": p.type.value, "unit": p.unit, "old": old,
                           "new": json.loads(format_value(p.type, p.new)), "final": old,
                           "outcome": Outcome.NOT_WRITTEN.value if p.old is not None
                           else Outcome.SKIPPED.value, "detail": "nothing was written"})
    else:
        for s in ctx.settings:
            params.append({"name": s.name, "type": None, "unit": "", "old": None,
                           "new": s.raw if isinstance(s.raw, int | float | str) else None,
                           "final": None, "outcome": Outcome.NOT_WRITTEN.value,
                           "detail": "nothing was written"})
    result = {ExitCode.USAGE: "invalid", ExitCode.NO_VEHICLE: "no-vehicle",
              ExitCode.REFUSED: "refused", ExitCode.LINK_LOST: "link-lost"}.get(
                  error.exit_code, "error")
    return {
        "schema": SCHEMA_VERSION, "command": "set-params", "ok": False,
        "exit_code": int(error.exit_code), "result": result, "message": error.message,
        "vehicle": vehicle_json(url, ctx.info), "warnings": ctx.warnings, "elapsed_s": 0.0,
        "params": params,
    }
