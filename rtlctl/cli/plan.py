"""`rtlctl plan`: the return the vehicle will fly from here (or from --from, offline)."""

from __future__ import annotations

import json
import sys
from typing import Annotated

import typer

from rtlctl.cli import app
from rtlctl.cli.options import (
    DEFAULT_CONNECT,
    AllOpt,
    ConnectOpt,
    JsonOpt,
    SysidOpt,
    TimeoutOpt,
)
from rtlctl.cli.runner import echo_lines, run_command
from rtlctl.errors import UsageError
from rtlctl.planning import (
    PlanReport,
    build_report,
    parse_airframe,
    parse_from,
    parse_rule,
    report_from_snapshot,
    report_to_dict,
    start_from_offset,
)
from rtlctl.planview import render
from rtlctl.returnlogic import Airframe, Rule
from rtlctl.selection import Selection


def offline_report(
    from_text: str,
    rule: Rule | None,
    profile: str | None,
    vehicle: str | None,
    in_fw: bool,
) -> PlanReport:
    from rtlctl.params.formats import profile_values

    north, east, up = parse_from(from_text)
    values, profile_vehicle = profile_values(profile) if profile else ({}, None)
    airframe = parse_airframe(vehicle) if vehicle else Airframe(profile_vehicle or "mc")
    if in_fw and airframe is not Airframe.VTOL:
        raise UsageError("--in-fw only applies to --vehicle vtol (a VTOL flying as a plane)")
    return build_report(
        start=start_from_offset(north, east, up),
        facts=None,
        airframe=airframe,
        in_fixed_wing=in_fw,
        vehicle_params=None,
        profile_params=values,
        rule_override=rule,
    )


async def online_report(
    url: str,
    timeout_s: float,
    rule: Rule | None,
    profile: str | None,
    selection: Selection | None = None,
) -> PlanReport:
    from rtlctl.gather import facts_from_info, read_plan_params
    from rtlctl.params.formats import profile_values
    from rtlctl.vehicle import connect

    values = profile_values(profile)[0] if profile else None
    async with connect(url, timeout_s, selection) as vehicle:
        info = await vehicle.info()
        await vehicle.wait_for_telemetry(timeout_s=min(timeout_s, 3.0))
        params = await read_plan_params(vehicle, info, timeout_s)
        snap = vehicle.snapshot()
        return report_from_snapshot(
            snap, facts_from_info(info, snap), params, profile_params=values, rule_override=rule
        )


def show(report: PlanReport, as_json: bool, fallback: bool) -> None:
    if as_json:
        sys.stdout.write(json.dumps(report_to_dict(report), indent=2) + "\n")
        sys.stdout.flush()
    else:
        echo_lines(render(report, fallback=fallback))


@app.command("plan")
def plan_command(
    rule: Annotated[
        str | None,
        typer.Option(
            "--rule",
            help="seed, px4-1.11, px4-1.13, px4-1.15 or px4-1.16. Default: the vehicle's PX4 "
            "release (online), else the seed page.",
        ),
    ] = None,
    from_: Annotated[
        str | None,
        typer.Option(
            "--from",
            help="Plan offline from NORTH,EAST,UP metres relative to home (no vehicle needed).",
        ),
    ] = None,
    profile: Annotated[
        str | None,
        typer.Option(
            "--profile",
            help="Parameter file (YAML, QGC .params, MAVProxy). Offline: the parameters; "
            "online: for the names the vehicle lacks.",
        ),
    ] = None,
    vehicle: Annotated[
        str | None, typer.Option("--vehicle", help="Offline: mc, fw or vtol (default mc).")
    ] = None,
    in_fw: Annotated[
        bool, typer.Option("--in-fw", help="Offline VTOL: flying as a plane when Return starts.")
    ] = False,
    fallback: Annotated[
        bool, typer.Option("--fallback", help="Show what rtlctl's offboard fallback would fly.")
    ] = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    timeout: TimeoutOpt = 10.0,
    as_json: JsonOpt = False,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
) -> None:
    """The return the vehicle would fly if Return started now: altitude and rule, phases, time.

    Online it reads the vehicle's position, home, release and parameters (nothing is written).
    Offline (--from) it needs no vehicle: parameters come from --profile, the rest from the
    rule's PX4 defaults (the plan lists which).

    \b
    Examples:
      rtlctl plan
      rtlctl plan --json
      rtlctl plan --from 150,0,20 --profile examples/profiles/default.yaml --rule px4-1.16
      rtlctl plan --from 400,0,60 --vehicle vtol --in-fw --rule px4-1.15

    \b
    Exit codes: 0 shown; 2 bad option or profile; 3 no vehicle;
    4 no position or home yet (wait for GPS, or plan offline with --from).
    """

    async def body() -> int:
        chosen = parse_rule(rule) if rule is not None else None
        if from_ is None:
            if vehicle is not None or in_fw:
                raise UsageError(
                    "--vehicle/--in-fw are for offline plans; add --from N,E,UP (online, the "
                    "vehicle says what it is)"
                )
            selection = Selection.of(sysid, all_vehicles)
            report = await online_report(connect, timeout, chosen, profile, selection)
        else:
            report = offline_report(from_, chosen, profile, vehicle, in_fw)
        show(report, as_json, fallback)
        return 0

    run_command(body)
