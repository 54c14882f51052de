"""`rtlctl set-params`, `get-params` and `diff`: parse, call rtlctl.params.session, render."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rtlctl.base.errors import ExitCode, RtlctlError, UsageError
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
from rtlctl.cli.params_output import (
    SCHEMA_VERSION,
    plan_table,
    print_json,
    report_table,
    set_json,
    vehicle_json,
    warn,
)
from rtlctl.cli.root import app
from rtlctl.cli.runner import run_command
from rtlctl.cli.streams import require_output
from rtlctl.cli.terrain_options import (
    TerrainMarginOpt,
    TerrainOpt,
    check_dry_run_terrain,
    dry_run_terrain,
)
from rtlctl.core.autopilots import describe

# The workflows (MAVSDK, YAML, rich) load when a command runs, not for `rtlctl --help`.
if TYPE_CHECKING:
    from rich.console import Console

    from rtlctl.params.formats import Format
    from rtlctl.params.session import Context, DiffRow, ParamRow, SetRequest
    from rtlctl.params.upload import Plan

def _fail(message: str, code: ExitCode) -> RtlctlError:
    err = RtlctlError(message)
    err.exit_code = code
    return err


ProfileArg = Annotated[str | None, typer.Argument(
    help="Profile file: rtlctl YAML (.yaml), QGroundControl .params, or MAVProxy/Mission "
         "Planner (NAME VALUE / NAME,VALUE).")]
ReturnAltOpt = Annotated[str | None, typer.Option(
    "--return-alt", help="Return altitude, m (PX4 RTL_RETURN_ALT; ArduCopter RTL_ALT in cm, "
                         "RTL_ALT_M on 4.7).")]
DescendAltOpt = Annotated[str | None, typer.Option(
    "--descend-alt", help="PX4 RTL_DESCEND_ALT, m.")]
LandDelayOpt = Annotated[str | None, typer.Option(
    "--land-delay", help="Wait over home before landing, s (PX4 RTL_LAND_DELAY, -1: hover/"
                         "circle forever; ArduCopter RTL_LOIT_TIME in ms).")]
FinalAltOpt = Annotated[str | None, typer.Option(
    "--final-alt", help="ArduCopter RTL_ALT_FINAL, m (0: land; above 0 it hovers there).")]
ClimbMinOpt = Annotated[str | None, typer.Option(
    "--climb-min", help="ArduCopter RTL_CLIMB_MIN, m.")]
ConeSlopeOpt = Annotated[str | None, typer.Option(
    "--cone-slope", help="ArduCopter RTL_CONE_SLOPE (0: no cone).")]
RtlSpeedOpt = Annotated[str | None, typer.Option(
    "--rtl-speed", help="ArduCopter RTL_SPEED, m/s (0: WPNAV_SPEED).")]
MinDistOpt = Annotated[str | None, typer.Option(
    "--min-dist", help="RTL_MIN_DIST, m.")]
ConeAngleOpt = Annotated[str | None, typer.Option(
    "--cone-angle", help="RTL_CONE_ANG, deg: 0, 25, 45, 65, 80 or 90.")]
RcOverrideOpt = Annotated[bool | None, typer.Option(
    "--rc-override/--no-rc-override",
    help="COM_RC_OVERRIDE bit 0: sticks take over Return (other bits kept).")]
LoiterRadiusOpt = Annotated[str | None, typer.Option(
    "--loiter-radius", help="NAV_LOITER_RAD, m.")]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", help="NAME=VALUE for any parameter (repeatable).")]
DryRunOpt = Annotated[bool, typer.Option(
    "--dry-run", help="Show the change and write nothing.")]
StrictOpt = Annotated[bool, typer.Option(
    "--strict", help="Fail (exit 4) instead of skipping parameters this autopilot lacks.")]


@app.command("set-params")
def set_params(
    profile: ProfileArg = None,
    return_alt: ReturnAltOpt = None,
    descend_alt: DescendAltOpt = None,
    land_delay: LandDelayOpt = None,
    final_alt: FinalAltOpt = None,
    climb_min: ClimbMinOpt = None,
    cone_slope: ConeSlopeOpt = None,
    rtl_speed: RtlSpeedOpt = None,
    min_dist: MinDistOpt = None,
    cone_angle: ConeAngleOpt = None,
    rc_override: RcOverrideOpt = None,
    loiter_radius: LoiterRadiusOpt = None,
    set_: SetOpt = None,
    dry_run: DryRunOpt = False,
    yes: YesOpt = False,
    strict: StrictOpt = False,
    json_out: JsonOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
    terrain: TerrainOpt = None,
    terrain_margin: TerrainMarginOpt = None,
) -> None:
    """Validate, upload and read back Return parameters, all or nothing, on PX4 or
    ArduCopter. Options and neutral profile keys (return_alt_m, …) are in metres and seconds and
    are translated to the autopilot's own parameters and units.

    With --all (or several --sysid) every selected vehicle gets the same profile, all at once,
    each all or nothing on its own; the report names each vehicle's result and the exit code
    is 0 only when every vehicle applied, else the most serious vehicle's code.

    Example, a fleet: rtlctl set-params examples/profiles/default.yaml --all --yes

    With --dry-run --terrain FILE: the return from where the vehicle flies now, with the
    values the dry run would write, checked against the elevation model.

    Exit codes: 0 written and verified (or nothing to change), 2 bad input, or several
    vehicles and no --sysid/--all (nothing sent), 3 no vehicle (or two sources claim one
    system id), 4 refused/cancelled (every value as it was), 7 link lost (report says which
    parameters are known written, known unchanged, unknown), 9 autopilot not supported.
    """
    from rtlctl.params.session import Context, SetRequest

    req = SetRequest(
        profile_path=profile,
        named={"--return-alt": return_alt, "--descend-alt": descend_alt,
               "--land-delay": land_delay, "--min-dist": min_dist,
               "--loiter-radius": loiter_radius, "--cone-angle": cone_angle,
               "--final-alt": final_alt, "--climb-min": climb_min, "--cone-slope": cone_slope,
               "--rtl-speed": rtl_speed},
        rc_override=rc_override, sets=list(set_ or []), dry_run=dry_run, strict=strict,
        connect_url=connect, timeout_s=timeout,
    )
    ctx = Context()

    async def body() -> int:
        return await _set_params(
            req, ctx, yes=yes, json_out=json_out, selection=(sysid, all_vehicles),
            terrain=terrain, terrain_margin=terrain_margin,
        )

    run_command(body, interrupted_message=ctx.interrupted_message)


async def _set_params(
    req: SetRequest,
    ctx: Context,
    *,
    yes: bool,
    json_out: bool,
    selection: tuple[list[int] | None, bool],
    terrain: list[str] | None,
    terrain_margin: float | None,
) -> int:
    """One vehicle's (or, via params_fleet, the fleet's) upload and its report; a failure
    still prints what is known (warnings, or the JSON document) before it exits."""
    from rich.console import Console

    from rtlctl.params.session import run_set_params

    connect, timeout, dry_run = req.connect_url, req.timeout_s, req.dry_run
    out = Console(stderr=json_out, highlight=False)
    err = Console(stderr=True, highlight=False)
    shown: list[bool] = []  # warnings already printed (with the confirmation table)

    async def confirm(plan: Plan, c: Context) -> bool:
        if yes:
            return True
        n = len(plan.writes)
        return typer.confirm(f"Write {n} parameter(s) to the vehicle?", default=False, err=True)

    try:
        if not (yes or dry_run or sys.stdin.isatty()):
            raise UsageError(
                "stdin is not a terminal, so set-params cannot ask for confirmation; pass "
                "--yes to write without asking (or --dry-run to only show the change)"
            )
        req.selection = Selection.of(*selection)
        dem = check_dry_run_terrain(terrain, terrain_margin, dry_run, req.selection)
        if is_fleet(req.selection):
            from rtlctl.cli.params_fleet import set_params_fleet

            return await set_params_fleet(req, yes=yes, json_out=json_out)
        report = await run_set_params(
            req, ctx, _confirm_with_table(confirm, out, err, shown, quiet=json_out and yes))
    except RtlctlError as exc:
        if is_fleet(req.selection):
            raise  # the fleet path reported it (one document for the fleet)
        if json_out:
            print_json(set_json(connect, ctx, None, exc))
        elif not shown and exc.exit_code is not ExitCode.USAGE:
            warn(ctx.warnings, err)  # bad input: its one line is all stderr says
        raise
    terrain_doc, terrain_lines = await dry_run_terrain(
        dem, terrain_margin, ctx.plan, connect, timeout, req.selection)
    if json_out:
        doc = set_json(connect, ctx, report, None)
        print_json(doc if terrain_doc is None else {**doc, "terrain": terrain_doc})
    else:
        for line in terrain_lines:
            out.print(line, markup=False)
        if not shown:
            warn(report.warnings, err)
        if report.result.value == "dry-run":
            if ctx.plan is not None:
                out.print(plan_table(ctx.plan, "dry run — nothing written"))
        else:
            out.print(report_table(report))
        out.print(report.message, markup=False)
    if not report.ok:
        raise _fail(report.message, report.exit_code)
    if ctx.interrupted:
        raise KeyboardInterrupt
    return 0


def _confirm_with_table(confirm: Any, out: Console, err: Console, shown: list[bool],
                        quiet: bool) -> Any:
    """Show the change (and the warnings) before asking; --json --yes shows nothing."""

    async def inner(plan: Plan, ctx: Context) -> bool:
        if not quiet:
            warn(ctx.warnings, err)
            shown.append(True)
            out.print(plan_table(plan, "change"))
        require_output("nothing was written")
        return bool(await confirm(plan, ctx))

    return inner


# ---------------------------------------------------------------- get-params


def _format_for(path: str | None, fmt: str | None) -> Format:
    from rtlctl.params.formats import FORMATS

    if fmt is not None:
        if fmt not in FORMATS:
            raise UsageError(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")
        return fmt
    suffix = Path(path or "").suffix.lower()
    if suffix == ".params":
        return "qgc"
    if suffix == ".param":
        return "missionplanner"
    if suffix in (".parm", ".txt"):
        return "mavproxy"
    return "yaml"


@app.command("get-params")
def get_params(
    all_params: Annotated[bool, typer.Option(
        "--all", help="Every parameter the vehicle has, not just the Return-related ones.")
    ] = False,
    json_out: JsonOpt = False,
    output: Annotated[str | None, typer.Option(
        "--output", "-o", help="Write a profile file (replaced atomically) instead of a table.")
    ] = None,
    fmt: Annotated[str | None, typer.Option(
        "--format", help="File format: yaml (rtlctl profile), qgc (.params), mavproxy (.parm) "
                         "or missionplanner (.param, NAME,VALUE). Default from the -o "
                         "extension, else yaml.")] = None,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    sysid: Annotated[int | None, typer.Option(
        "--sysid", metavar="N", help="The vehicle with MAVLink system id N, when several "
        "answer (here --all means every parameter, so one vehicle at a time).")] = None,
) -> None:
    """Read the Return parameters: name, value, unit, default, what it does. The exported file
    round-trips through `rtlctl set-params`.

    Example: rtlctl get-params -o field.params   (QGC format, from the extension)

    Exit codes: 0 read (and written to -o FILE), 2 bad option or output path, 3 no vehicle,
    7 link lost.
    """

    from rich.console import Console

    from rtlctl.base.outpaths import write_atomically
    from rtlctl.params.formats import ExportRow, dump
    from rtlctl.params.session import run_get_params

    async def body() -> int:
        file_format = _format_for(output, fmt) if (output or fmt) else None
        if output is not None:
            from rtlctl.base.outpaths import ensure_writable

            ensure_writable(output, "-o", "field.params")
        selection = Selection.of([sysid] if sysid is not None else ())
        info, rows, missing = await run_get_params(connect, timeout, all_params, selection)
        if file_format is not None:
            text = dump(file_format, [ExportRow(r.name, r.type, r.value, r.unit, r.description,
                                                r.int_bits) for r in rows],
                        header=f"exported by rtlctl get-params from {describe(info)} "
                               f"({info.vehicle_type}), sysid {info.sysid}",
                        vehicle=info.vehicle_type)
            if output is not None:
                write_atomically(output, text, what="-o")
                if not json_out:
                    Console(stderr=True).print(f"wrote {len(rows)} parameters to {output}",
                                               markup=False, highlight=False)
            elif not json_out:
                sys.stdout.write(text)
        if json_out:
            print_json({"schema": SCHEMA_VERSION, "command": "get-params",
                         "vehicle": vehicle_json(connect, info),
                         "params": [r.as_json() for r in rows], "missing": missing,
                         "output": output})
        elif file_format is None:
            _render_params(rows, missing)
        return 0

    run_command(body)


def _render_params(rows: list[ParamRow], missing: list[str]) -> None:
    from rich.console import Console
    from rich.table import Table

    from rtlctl.params.validate import format_value

    console = Console(highlight=False)
    table = Table()
    for col in ("name", "value", "unit", "default", "what it does"):
        table.add_column(col, justify="right" if col in ("value", "default") else "left",
                         overflow="fold")
    for r in rows:
        default = "—" if r.default is None else format_value(r.type, r.default)
        table.add_row(r.name, format_value(r.type, r.value), r.unit, default, r.description)
    console.print(table)
    if missing:
        console.print(f"not on this autopilot: {', '.join(missing)}", markup=False)


# ---------------------------------------------------------------- diff


@app.command("diff")
def diff(
    profile: Annotated[str, typer.Argument(help="Profile file (YAML, QGC .params, MAVProxy).")],
    json_out: JsonOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
) -> None:
    """What differs between the vehicle and PROFILE. Exit 1 if anything differs, 0 if not
    (a parameter the autopilot lacks is reported as missing with a warning, not a difference).

    With --all (or several --sysid): one line per vehicle (same, or what differs); exit 1 if
    any vehicle differs; --json has one document per vehicle."""

    from rich.console import Console

    from rtlctl.params.session import exit_code_for_diff, run_diff

    async def body() -> int:
        selection = Selection.of(sysid, all_vehicles)
        if is_fleet(selection):
            from rtlctl.cli.params_fleet import diff_fleet

            return await diff_fleet(profile, connect, timeout, selection, json_out=json_out)
        info, rows, warnings = await run_diff(profile, connect, timeout, selection)
        code = exit_code_for_diff(rows)
        if json_out:
            print_json({"schema": SCHEMA_VERSION, "command": "diff",
                         "vehicle": vehicle_json(connect, info), "profile": profile,
                         "differs": code is ExitCode.DIFFERS, "warnings": warnings,
                         "params": [r.as_json() for r in rows]})
        else:
            warn(warnings, Console(stderr=True, highlight=False))
            _render_diff(rows)
        return int(code)

    run_command(body)


def _render_diff(rows: list[DiffRow]) -> None:
    from rich.console import Console
    from rich.table import Table

    from rtlctl.params.validate import format_value

    console = Console(highlight=False)
    table = Table()
    for col in ("parameter", "vehicle", "profile", "unit", ""):
        table.add_column(col, justify="right" if col in ("vehicle", "profile") else "left")
    for r in rows:
        table.add_row(r.name, format_value(r.type, r.vehicle), format_value(r.type, r.profile),
                      r.unit, r.status)
    console.print(table)
    n = sum(r.status == "differs" for r in rows)
    console.print(f"{n} parameter(s) differ" if n else "the vehicle matches the profile",
                  markup=False)
