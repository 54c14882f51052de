"""`rtlctl rally set|get|clear`: parse, call rtlctl.rally.session, render."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rtlctl.base.errors import RtlctlError, UsageError
from rtlctl.base.waypoints import Frame, RallyPoint
from rtlctl.cli.options import (
    DEFAULT_CONNECT,
    ConnectOpt,
    JsonOpt,
    SigningKeyFileOpt,
    SigningKeyOpt,
    TimeoutOpt,
    YesOpt,
)
from rtlctl.cli.root import app
from rtlctl.cli.runner import run_command
from rtlctl.cli.streams import require_output
from rtlctl.core.returnlogic import haversine_m

# The rally workflows (MAVSDK, YAML, rich) load when a command runs, not for `rtlctl --help`.
if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from rtlctl.rally.files import FileKind, Home
    from rtlctl.rally.session import RallyContext
    from rtlctl.rally.upload import RallyReport
    from rtlctl.vehicle import VehicleInfo

SCHEMA_VERSION = 1
EXIT_CODES = ("Exit codes: 0 done (or nothing to change), 2 bad file/option (nothing sent), "
              "3 no vehicle, 4 refused or rolled back (the vehicle's rally points are as they "
              "were), 7 link lost (the message says what is known).")

rally_app = typer.Typer(
    name="rally",
    help=(
        "Read, write and clear the vehicle's rally points (where PX4's Return may go instead "
        "of home). Files: rtlctl YAML (points: lat_deg/lon_deg/alt_m + frame amsl|home, or "
        "north_m/east_m/up_m from home) or a QGroundControl .plan (its rallyPoints).\n\n"
        + EXIT_CODES
    ),
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(rally_app, name="rally")


# ---------------------------------------------------------------- rendering


_FRAME_WORDS = {0: "amsl", 3: "home", 5: "amsl", 6: "home"}


def _frame_name(frame: int) -> str:
    if frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT):
        return "home" if frame == Frame.GLOBAL_RELATIVE_ALT else "home (frame 6!)"
    if frame in (Frame.GLOBAL, Frame.GLOBAL_INT):
        return "amsl" if frame == Frame.GLOBAL else "amsl (frame 5!)"
    return f"frame {frame}!"


def point_json(i: int, p: RallyPoint, home: Home | None,
               info: VehicleInfo | None = None) -> dict[str, Any]:
    from rtlctl.rally.session import return_safe

    doc: dict[str, Any] = {
        "index": i, "lat_deg": round(p.lat_deg, 7), "lon_deg": round(p.lon_deg, 7),
        "alt_m": round(p.alt_m, 3), "frame": int(p.frame),
        "frame_name": _FRAME_WORDS.get(int(p.frame)),
        "return_safe": return_safe(p, info), "alt_amsl_m": None, "north_m": None,
        "east_m": None, "distance_m": None,
    }
    if home is not None:
        from rtlctl.rally.files import local_of

        n, e = local_of(p, home)
        doc.update(alt_amsl_m=round(p.alt_amsl_m(home[2]), 2), north_m=round(n, 1),
                   east_m=round(e, 1),
                   distance_m=round(haversine_m(home[0], home[1], p.lat_deg, p.lon_deg), 1))
    return doc


def _points_json(points: tuple[RallyPoint, ...] | None, ctx: RallyContext) -> Any:
    return None if points is None else [point_json(i, p, ctx.home, ctx.info)
                                        for i, p in enumerate(points, start=1)]


def _vehicle_json(url: str, info: VehicleInfo | None) -> dict[str, Any] | None:
    if info is None:
        return None
    return {"connect": url, "sysid": info.sysid, "type": info.vehicle_type,
            "autopilot": info.autopilot, "release": info.release}


def _home_json(home: Home | None) -> dict[str, float] | None:
    return None if home is None else {"lat_deg": home[0], "lon_deg": home[1],
                                      "alt_amsl_m": home[2]}


def _print_json(doc: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    sys.stdout.flush()


def _table(title: str, points: tuple[RallyPoint, ...], home: Home | None) -> Table:
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for col in ("#", "lat", "lon", "alt m", "frame", "alt AMSL", "N m", "E m", "from home"):
        table.add_column(col, justify="left" if col in ("frame",) else "right")
    for i, p in enumerate(points, start=1):
        j = point_json(i, p, home)
        dash = "—"
        table.add_row(str(i), f"{p.lat_deg:.7f}", f"{p.lon_deg:.7f}", f"{p.alt_m:g}",
                      _frame_name(int(p.frame)),
                      dash if j["alt_amsl_m"] is None else f"{j['alt_amsl_m']:g}",
                      dash if j["north_m"] is None else f"{j['north_m']:.0f}",
                      dash if j["east_m"] is None else f"{j['east_m']:.0f}",
                      dash if j["distance_m"] is None else f"{j['distance_m']:.0f} m")
    if not points:
        table.add_row("—", "none", "", "", "", "", "", "", "")
    return table


def _warn(lines: list[str], console: Console) -> None:
    for w in lines:
        console.print(f"warning: {w}", highlight=False, markup=False)


# ---------------------------------------------------------------- set


def _set_json(url: str, path: str, ctx: RallyContext, report: RallyReport | None,
              error: RtlctlError | None) -> dict[str, Any]:
    from rtlctl.rally.session import RALLY_CAPACITY
    from rtlctl.rally.upload import result_for_exit

    if report is not None:
        result, code, message, ok = (report.result.value, int(report.exit_code),
                                     report.message, report.ok)
        final, elapsed = report.final, round(report.elapsed_s, 3)
    else:
        assert error is not None
        result, code = result_for_exit(error.exit_code).value, int(error.exit_code)
        message, ok, final, elapsed = error.message, False, ctx.previous, 0.0
    return {
        "schema": SCHEMA_VERSION, "command": "rally set", "ok": ok, "exit_code": code,
        "result": result, "message": message, "file": path,
        "vehicle": _vehicle_json(url, ctx.info), "home": _home_json(ctx.home),
        "capacity": RALLY_CAPACITY, "warnings": ctx.warnings, "elapsed_s": elapsed,
        "requested": _points_json(ctx.requested, ctx),
        "previous": _points_json(ctx.previous, ctx),
        "final": _points_json(final, ctx),
    }


def _require_yes_or_tty(yes: bool, dry_run: bool, what: str) -> None:
    if not (yes or dry_run or sys.stdin.isatty()):
        raise UsageError(f"stdin is not a terminal, so {what} cannot ask for confirmation; "
                         "pass --yes to go ahead without asking"
                         + (" (or --dry-run to only show the change)" if what == "rally set"
                            else ""))


@rally_app.command("set")
def rally_set(
    file: Annotated[str, typer.Argument(
        help="rtlctl rally YAML (points: ...) or QGroundControl .plan (its rallyPoints).")],
    dry_run: Annotated[bool, typer.Option(
        "--dry-run", help="Show the change and send nothing.")] = False,
    yes: YesOpt = False,
    json_out: JsonOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
) -> None:
    """Replace the vehicle's rally points with FILE's, all or nothing.

    Every value is checked before anything is sent (coordinates, finite numbers, at most 32
    points, frames); points are written in frame 0 (amsl) or 3 (home) only — never frame 6,
    which PX4's Return cannot use. After the upload rtlctl reads the list back and compares
    (lat/lon to 1e-7°, alt to 1 cm, frame exact); on any difference it restores the previous
    points and exits 4.

    Example: rtlctl rally set field.plan --dry-run

    """
    from rich.console import Console

    from rtlctl.rally.session import RallyContext, run_rally_set

    out = Console(stderr=json_out, highlight=False)
    err = Console(stderr=True, highlight=False)
    ctx = RallyContext()
    shown: list[bool] = []

    async def confirm(c: RallyContext) -> bool:
        if not (json_out and yes):
            _warn(c.warnings, err)
            shown.append(True)
            out.print(_table("now on the vehicle", c.previous or (), c.home))
            out.print(_table("to write", c.requested, c.home))
        require_output("nothing was written")  # its report could not be shown
        if yes:
            return True
        return typer.confirm(f"Replace {len(c.previous or ())} rally point(s) with "
                             f"{len(c.requested)}?", default=False, err=True)

    async def body() -> int:
        try:
            _require_yes_or_tty(yes, dry_run, "rally set")
            report = await run_rally_set(file, connect, timeout, dry_run, ctx, confirm)
        except RtlctlError as exc:
            if json_out:
                _print_json(_set_json(connect, file, ctx, None, exc))
            elif not shown:
                _warn(ctx.warnings, err)
            raise
        if json_out:
            _print_json(_set_json(connect, file, ctx, report, None))
        else:
            if not shown:
                _warn(report.warnings, err)
            if report.result.value == "dry-run":
                out.print(_table("now on the vehicle", report.previous or (), ctx.home))
                out.print(_table("would write (dry run — nothing sent)", report.requested,
                                 ctx.home))
            elif report.final is not None and report.ok:
                out.print(_table("on the vehicle now", report.final, ctx.home))
            out.print(report.message, markup=False)
        if not report.ok:
            failure = RtlctlError(report.message)
            failure.exit_code = report.exit_code
            raise failure
        return 0

    run_command(body)


rally_set.__doc__ = (rally_set.__doc__ or "") + EXIT_CODES


# ---------------------------------------------------------------- get


def _kind_for(path: str | None, fmt: str | None) -> FileKind:
    if fmt is not None:
        if fmt not in ("yaml", "plan"):
            raise UsageError(f"--format {fmt!r}: use yaml or plan")
        return "plan" if fmt == "plan" else "yaml"
    return "plan" if Path(path or "").suffix.lower() == ".plan" else "yaml"


@rally_app.command("get")
def rally_get(
    output: Annotated[str | None, typer.Option(
        "--output", "-o", help="Write the points to FILE (replaced atomically; an existing "
                               ".plan keeps its mission and geofence).")] = None,
    fmt: Annotated[str | None, typer.Option(
        "--format", help="yaml (rtlctl rally file) or plan (QGroundControl). Default from the "
                         "-o extension (.plan → plan), else yaml; without -o it prints the file."
    )] = None,
    json_out: JsonOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
) -> None:
    """Read the vehicle's rally points, with their frame and distance from home. The file
    round-trips through `rtlctl rally set`; a point stored in a frame PX4's Return cannot use
    (frame 6) is flagged.

    Example: rtlctl rally get -o field.plan

    Exit codes: 0 read (and written), 2 bad option or output path, 3 no vehicle, 7 link lost.
    """

    from rich.console import Console

    from rtlctl.rally.files import plan_json, rally_yaml, write_rally_file
    from rtlctl.rally.session import RALLY_CAPACITY, RallyContext, run_rally_get

    async def body() -> int:
        kind = _kind_for(output, fmt) if (output or fmt) else None
        if output is not None:
            from rtlctl.base.outpaths import ensure_writable

            ensure_writable(output, "-o", "field.plan")
        ctx = RallyContext()
        points = await run_rally_get(connect, timeout, ctx)
        err = Console(stderr=True, highlight=False)
        source = f"{connect} (sysid {ctx.info.sysid})" if ctx.info else connect
        if output is not None and kind is not None:
            write_rally_file(output, points, ctx.home, kind, source)
        elif kind is not None and not json_out:
            sys.stdout.write(plan_json(points, ctx.home) if kind == "plan"
                             else rally_yaml(points, ctx.home, source))
        if json_out:
            _print_json({"schema": SCHEMA_VERSION, "command": "rally get",
                         "vehicle": _vehicle_json(connect, ctx.info), "home": _home_json(ctx.home),
                         "capacity": RALLY_CAPACITY, "points": _points_json(points, ctx),
                         "warnings": ctx.warnings, "output": output, "format": kind})
            return 0
        _warn(ctx.warnings, err)
        if kind is None:
            Console(highlight=False).print(_table(f"{len(points)} rally point(s)", points,
                                                  ctx.home))
        if output is not None:
            err.print(f"wrote {len(points)} rally point(s) to {output}", markup=False)
        return 0

    run_command(body)


# ---------------------------------------------------------------- clear


@rally_app.command("clear")
def rally_clear(
    yes: YesOpt = False,
    json_out: JsonOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
) -> None:
    """Remove every rally point from the vehicle (Return then goes home, or to a mission
    landing with RTL_TYPE 1/3), and check that none is left.

    """
    from rich.console import Console

    from rtlctl.rally.session import RallyContext, run_rally_clear

    err = Console(stderr=True, highlight=False)
    ctx = RallyContext()

    async def confirm(c: RallyContext) -> bool:
        if yes:
            return True
        err.print(_table("now on the vehicle", c.previous or (), c.home))
        return typer.confirm(f"Remove all {len(c.previous or ())} rally point(s)?",
                             default=False, err=True)

    async def body() -> int:
        try:
            _require_yes_or_tty(yes, False, "rally clear")
            report = await run_rally_clear(connect, timeout, ctx, confirm)
        except RtlctlError as exc:
            if json_out:
                _print_json(_clear_json(connect, ctx, None, exc))
            raise
        if json_out:
            _print_json(_clear_json(connect, ctx, report, None))
        else:
            Console(highlight=False).print(report.message, markup=False)
        if not report.ok:
            failure = RtlctlError(report.message)
            failure.exit_code = report.exit_code
            raise failure
        return 0

    run_command(body)


rally_clear.__doc__ = (rally_clear.__doc__ or "") + EXIT_CODES


def _clear_json(url: str, ctx: RallyContext, report: RallyReport | None,
                error: RtlctlError | None) -> dict[str, Any]:
    from rtlctl.rally.upload import result_for_exit

    if report is not None:
        result, code, message = report.result.value, int(report.exit_code), report.message
        final = report.final
    else:
        assert error is not None
        result, code = result_for_exit(error.exit_code).value, int(error.exit_code)
        message, final = error.message, ctx.previous
    return {"schema": SCHEMA_VERSION, "command": "rally clear", "ok": code == 0,
            "exit_code": code, "result": result, "message": message,
            "vehicle": _vehicle_json(url, ctx.info), "home": _home_json(ctx.home),
            "previous": _points_json(ctx.previous, ctx),
            "final": _points_json(final, ctx)}
