"""`rtlctl check CHECKLIST`: run a field checklist against the vehicle; exit 0 pass, 1 fail."""

from __future__ import annotations

import json
import sys
from typing import TYPE_CHECKING, Annotated

import typer

from rtlctl.base.selection import Selection, is_fleet
from rtlctl.cli.options import (
    DEFAULT_CONNECT,
    AllOpt,
    ConnectOpt,
    JsonOpt,
    SigningKeyFileOpt,
    SigningKeyOpt,
    SysidOpt,
    TimeoutOpt,
    YesOpt,
)
from rtlctl.cli.root import app
from rtlctl.cli.runner import echo_lines, run_command
from rtlctl.cli.terrain_options import TerrainOpt

if TYPE_CHECKING:  # the checklist machinery loads when `check` runs, not for `--help`
    from rtlctl.checklist import CheckReport
    from rtlctl.checklist.model import Checklist

TELEMETRY_WARMUP_S = 3.0  # position, home, battery and GPS arrive within a second or two


async def ask_on_terminal(question: str) -> bool:
    """typer.confirm on stderr (stdout may carry --json), off the event loop."""
    import asyncio

    loop = asyncio.get_running_loop()
    return bool(
        await loop.run_in_executor(None, lambda: typer.confirm(question, default=False, err=True))
    )


ChecklistArg = Annotated[str, typer.Argument(help="Checklist YAML file (examples/checklists/).")]
JunitOpt = Annotated[
    str | None, typer.Option("--junit", help="Also write JUnit XML (one test case a step).")
]


@app.command("check")
def check_command(
    checklist: ChecklistArg,
    junit: JunitOpt = None,
    yes: YesOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    as_json: JsonOpt = False,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
    terrain: TerrainOpt = None,
) -> None:
    """Run every step of a checklist; ✔ pass, ✘ fail, ! warning or skipped.

    Every step runs (unless the checklist sets stop_on_fail) and shows what it measured
    against its threshold. The file is checked before connecting: a typo names its line and
    field. The vehicle is never changed, except by a `params` step with `apply: true`.
    A `confirm` step asks on the terminal; without one it fails unless --yes.

    \b
    Examples:
      rtlctl check examples/checklists/preflight.yaml
      rtlctl check preflight.yaml --yes --json > preflight.json
      rtlctl check preflight.yaml --yes --junit reports/preflight.xml

    \b
    Step types: gps, home, battery, params, return_altitude, return_available,
    destination, terrain_clearance (needs --terrain FILE), link, mode, armed, confirm, wait
    (examples/checklists/, README).

    \b
    Fleet (--all, or several --sysid): every vehicle runs the checklist at once; each
    vehicle's step lines start with [ID]; the verdict is PASS only when every vehicle
    passed; --json has one report per vehicle; --junit one testsuite per vehicle.

    \b
    Exit codes: 0 all steps passed (warnings allowed); 1 a step failed;
    2 bad checklist or option, or several vehicles and no --sysid/--all (nothing sent);
    3 no vehicle (or two sources claim one system id); 130 Ctrl-C.
    """

    async def body() -> int:
        return await _run_check(
            checklist, junit, connect, timeout, sysid, all_vehicles,
            yes=yes, as_json=as_json, terrain=terrain,
        )

    run_command(body)


async def _run_check(
    checklist: str,
    junit: str | None,
    connect: str,
    timeout: float,
    sysid: list[int] | None,
    all_vehicles: bool,
    *,
    yes: bool,
    as_json: bool,
    terrain: list[str] | None,
) -> int:
    """The checklist run behind `check`: the file is loaded (and --junit checked writable)
    before connecting, so a typo costs nothing on the link."""
    from rtlctl.checklist import RunOptions, StepResult, load_checklist, run_checklist
    from rtlctl.checklist.junit import check_writable
    from rtlctl.checklist.render import step_line
    from rtlctl.core.autopilots import Command, describe, require
    from rtlctl.flows.gather import VehicleProbe
    from rtlctl.vehicle import connect as connect_vehicle

    cl = load_checklist(checklist)  # a bad file stops here, before connecting (exit 2)
    cl = checklist_terrain(cl, terrain)
    if junit is not None:
        check_writable(junit)

    def live(result: StepResult) -> None:
        if not as_json:
            echo_lines([step_line(result)])

    interactive = sys.stdin.isatty()
    selection = Selection.of(sysid, all_vehicles)
    if is_fleet(selection):
        from rtlctl.cli.check_fleet import check_fleet

        return await check_fleet(
            cl, selection, connect, timeout, yes=yes, junit=junit, as_json=as_json,
            ask=ask_on_terminal if interactive else None,
        )
    options = RunOptions(
        assume_yes=yes, ask=ask_on_terminal if interactive else None, on_result=live
    )
    async with connect_vehicle(connect, timeout, selection) as vehicle:
        info = await vehicle.info()
        require(info, Command.CHECK)
        await vehicle.wait_for_telemetry(timeout_s=min(timeout, TELEMETRY_WARMUP_S))
        if not as_json:
            echo_lines([f"{cl.name} — {describe(info)}, {info.vehicle_type}"])
        report = await run_checklist(cl, VehicleProbe(vehicle, info, timeout), options)
    finish(report, as_json, junit)
    return 0 if report.passed else 1


def checklist_terrain(cl: Checklist, terrain: list[str] | None) -> Checklist:
    """`--terrain FILE` opened (exit 2 on a bad file) into the checklist's terrain steps."""
    from rtlctl.checklist.terrain_check import with_dem

    if not terrain:
        return with_dem(cl, None)
    from rtlctl.base.dem import open_dem

    return with_dem(cl, open_dem(terrain))


def finish(report: CheckReport, as_json: bool, junit: str | None) -> None:
    from rtlctl.checklist.junit import write_junit
    from rtlctl.checklist.render import verdict_line

    if junit is not None:
        write_junit(junit, report)
    if as_json:
        sys.stdout.write(json.dumps(report.as_json(), indent=2) + "\n")
        sys.stdout.flush()
    else:
        echo_lines([verdict_line(report)])
