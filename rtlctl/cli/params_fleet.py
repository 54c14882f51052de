"""`set-params --all` (or several --sysid): run, then render one result per vehicle."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from rtlctl.base.errors import ExitCode, RtlctlError
from rtlctl.base.fleetrun import most_serious, run_per_vehicle
from rtlctl.base.selection import Selection, id_list
from rtlctl.params.fleet import PlannedChange, VehicleSet, check_offline, run_set_params_fleet
from rtlctl.params.session import SetRequest
from rtlctl.params.upload import Outcome, Plan
from rtlctl.params.validate import format_value

SCHEMA_VERSION = 1


def _result_name(v: VehicleSet) -> str:
    if v.report is not None:
        return v.report.result.value
    assert v.error is not None
    return {ExitCode.USAGE: "invalid", ExitCode.NO_VEHICLE: "no-vehicle",
            ExitCode.REFUSED: "refused", ExitCode.LINK_LOST: "link-lost"}.get(
                v.error.exit_code, "error")


def _code(v: VehicleSet) -> ExitCode:
    if v.report is not None:
        return v.report.exit_code
    assert v.error is not None
    return v.error.exit_code


def _message(v: VehicleSet) -> str:
    return v.report.message if v.report is not None else (v.error.message if v.error else "")


def same_changes(planned: Sequence[PlannedChange]) -> list[tuple[list[int], Plan, list[str]]]:
    """Vehicles whose change (and warnings) are the same, grouped: one table for a uniform
    fleet instead of twenty identical ones."""
    groups: dict[object, tuple[list[int], Plan, list[str]]] = {}
    for sysid, plan, ctx in planned:
        key = (plan.rows, tuple(ctx.warnings))
        if key not in groups:
            groups[key] = ([], plan, list(ctx.warnings))
        groups[key][0].append(sysid)
    return list(groups.values())


def fleet_json(url: str, results: Sequence[VehicleSet]) -> dict[str, Any]:
    from rtlctl.cli.params_output import set_json

    code = most_serious(_code(v) for v in results)
    vehicles = []
    for v in results:
        doc = set_json(url, v.ctx, v.report, v.error)
        vehicles.append({"sysid": v.sysid, **doc})
    return {
        "schema": SCHEMA_VERSION, "command": "set-params", "fleet": True,
        "ok": code is ExitCode.OK, "exit_code": int(code), "message": summary(results),
        "vehicles": vehicles,
    }


def summary(results: Sequence[VehicleSet]) -> str:
    """One line: how many applied, and each other vehicle by id with its result."""
    bad = [v for v in results if _code(v) is not ExitCode.OK]
    n = len(results)
    if not bad:
        return f"all {n} vehicles applied (or already had every value)"
    named = "; ".join(f"sysid {v.sysid} {_result_name(v)}: {_message(v)}" for v in bad)
    return f"{n - len(bad)} of {n} vehicles applied; not applied — {named}"


def _summary_table(results: Sequence[VehicleSet]) -> Table:
    table = Table(title="set-params per vehicle", title_justify="left")
    for col in ("sysid", "result", "written", "message"):
        table.add_column(col, justify="right" if col in ("sysid", "written") else "left")
    for v in results:
        written = "" if v.report is None else str(len(v.report.by_outcome(Outcome.WRITTEN)))
        table.add_row(str(v.sysid), _result_name(v), written, _message(v))
    return table


async def set_params_fleet(req: SetRequest, *, yes: bool, json_out: bool) -> int:
    from rtlctl.cli.params_output import plan_table, report_table, warn
    from rtlctl.vehicle import connect_fleet

    out = Console(stderr=json_out, highlight=False)
    err = Console(stderr=True, highlight=False)

    async def confirm_all(planned: Sequence[PlannedChange]) -> bool:
        if not (json_out and yes):
            for sysids, plan, warnings in same_changes(planned):
                warn([f"sysid {id_list(sysids)}: {w}" for w in warnings], err)
                out.print(plan_table(plan, f"sysid {id_list(sysids)}: change"))
        if yes:
            return True
        n = sum(len(plan.writes) for _s, plan, _c in planned)
        return typer.confirm(
            f"Write {n} parameter(s) to {len(planned)} vehicle(s)?", default=False, err=True
        )

    try:
        check_offline(req)
        async with connect_fleet(req.connect_url, req.timeout_s, req.selection) as fleet:
            results = await run_set_params_fleet(req, fleet.vehicles, confirm_all)
    except RtlctlError as exc:  # stopped before any vehicle's workflow: nothing was written
        if json_out:
            doc = {"schema": SCHEMA_VERSION, "command": "set-params", "fleet": True, "ok": False,
                   "exit_code": int(exc.exit_code), "message": exc.message, "vehicles": []}
            sys.stdout.write(json.dumps(doc, indent=2) + "\n")
        raise
    code = most_serious(_code(v) for v in results)
    if json_out:
        sys.stdout.write(json.dumps(fleet_json(req.connect_url, results), indent=2) + "\n")
        sys.stdout.flush()
    else:
        for v in results:
            if v.report is not None and _code(v) is not ExitCode.OK:
                out.print(f"sysid {v.sysid}:", markup=False)
                out.print(report_table(v.report))
        out.print(_summary_table(results))
    if code is not ExitCode.OK:
        error = RtlctlError(summary(results))
        error.exit_code = code
        raise error
    if not json_out:
        out.print(summary(results), markup=False)
    return 0


async def diff_fleet(
    profile_path: str, url: str, timeout_s: float, selection: Selection, *, json_out: bool
) -> int:
    """`diff --all`: the profile against every selected vehicle at once."""
    from rtlctl.cli.params_output import vehicle_json
    from rtlctl.params.formats import read_profile
    from rtlctl.params.session import diff_on, exit_code_for_diff, precheck_offline
    from rtlctl.vehicle import connect_fleet

    profile = read_profile(profile_path)
    precheck_offline(profile.raw_settings(None))  # a bad profile: exit 2 before connecting
    async with connect_fleet(url, timeout_s, selection) as fleet:
        outcomes = await run_per_vehicle(fleet.vehicles, lambda v: diff_on(v, profile, timeout_s))
    codes = [o.exit_code if o.value is None else exit_code_for_diff(o.value[1])
             for o in outcomes]
    code = most_serious(codes)
    differing = [o.sysid for o, c in zip(outcomes, codes, strict=True) if c is ExitCode.DIFFERS]
    if json_out:
        vehicles: list[dict[str, Any]] = []
        for o in outcomes:
            if o.value is None:
                vehicles.append({"sysid": o.sysid, "error": o.error.message if o.error else "",
                                 "exit_code": int(o.exit_code)})
                continue
            info, rows, warnings = o.value
            vehicles.append({"sysid": o.sysid, "vehicle": vehicle_json(url, info),
                             "differs": exit_code_for_diff(rows) is ExitCode.DIFFERS,
                             "warnings": warnings, "params": [r.as_json() for r in rows]})
        doc = {"schema": SCHEMA_VERSION, "command": "diff", "fleet": True, "profile": profile_path,
               "differs": bool(differing), "vehicles": vehicles}
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
        sys.stdout.flush()
    else:
        out = Console(highlight=False)
        for o in outcomes:
            if o.value is None:
                continue
            rows = o.value[1]
            diffs = [f"{r.name} {format_value(r.type, r.vehicle)} (profile "
                     f"{format_value(r.type, r.profile)})" for r in rows if r.status == "differs"]
            out.print(f"sysid {o.sysid}: " + ("differs: " + ", ".join(diffs) if diffs
                                              else "matches the profile"), markup=False)
        out.print(f"{len(differing)} of {len(outcomes)} vehicles differ (sysid "
                  f"{id_list(differing)})" if differing else
                  f"all {len(outcomes)} vehicles match the profile", markup=False)
    errors = [o for o in outcomes if o.error is not None]
    if errors:
        error = RtlctlError("; ".join(f"sysid {o.sysid}: {o.error.message}" for o in errors
                                      if o.error is not None))
        error.exit_code = code
        raise error
    return int(code)
