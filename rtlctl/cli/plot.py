"""`rtlctl plot FILE -o return.png`: a recorded return drawn over its plan."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import given
from rtlctl.base.outpaths import ensure_writable
from rtlctl.cli.root import app
from rtlctl.cli.runner import run_command
from rtlctl.core.planning import parse_airframe, parse_rule, profile_points, return_params_for
from rtlctl.core.returnlogic import Airframe, Plan, Rule, plan_return
from rtlctl.ui.plot import Recording


@app.command("plot")
def plot_command(
    recording: Annotated[str, typer.Argument(help="A --record file (.csv or .jsonl).")],
    output: Annotated[
        str | None, typer.Option("--output", "-o", help="PNG to write (default: FILE.png).")
    ] = None,
    rule: Annotated[
        str | None,
        typer.Option("--rule", help="Plan afresh with this rule instead of the recorded plan."),
    ] = None,
    profile: Annotated[
        str | None,
        typer.Option("--profile", help="Plan afresh with this parameter file's values."),
    ] = None,
    vehicle: Annotated[
        str | None, typer.Option("--vehicle", help="mc, fw or vtol, for a fresh plan.")
    ] = None,
    title: Annotated[str | None, typer.Option("--title", help="Figure title.")] = None,
) -> None:
    """Altitude against distance from home and the ground track, with the plan drawn over.

    The plan drawn is the one the recording holds (`rtlctl return --record`); give --rule,
    --profile or --vehicle to plan afresh from where the return started (needed for
    recordings without a plan, such as PX4 logs). Default rule for a fresh plan: seed;
    default vehicle: the profile's, else mc.

    \b
    Examples:
      rtlctl plot return.csv -o return.png
      rtlctl plot flight.csv --rule px4-1.16 --profile examples/profiles/default.yaml

    \b
    Needs the optional matplotlib extra: pip install 'rtlctl[plot]'.
    Exit codes: 0 written; 2 bad file or option, or matplotlib missing.
    """

    async def body() -> int:
        from rtlctl.ui import plot as plotting

        chosen = given(output, "-o", "return.png")
        out = Path(chosen) if chosen is not None else Path(recording).with_suffix(".png")
        if out.suffix.lower() != ".png":
            raise UsageError(f"-o {out}: rtlctl plot writes PNG; name the file *.png")
        ensure_writable(out, "-o", "return.png")
        plotting.load_matplotlib()  # fail early (exit 2) before reading a large file
        rec = plotting.read_recording(recording)
        start = plotting.return_start(rec)
        planned = None
        label = "plan (recorded)"
        loiter: float | None = None
        if rule is not None or profile is not None or vehicle is not None:
            plan = fresh_plan(rec, start, rule, profile, vehicle)
            planned = profile_points(plan)
            label = f"plan ({plan.rule.value})"
            if plan.airframe is Airframe.FW:
                loiter = plan.params.loiter_radius_m
        elif start is not None:
            planned = plotting.planned_from_recording(rec, start)
        written = plotting.draw(
            rec, planned, out, title=title, plan_label=label, loiter_radius_m=loiter
        )
        note = "" if planned else " (no plan in the recording: give --rule/--profile to draw one)"
        typer.echo(f"wrote {written}{note}")
        return 0

    run_command(body)


def fresh_plan(
    rec: Recording, start: int | None, rule: str | None, profile: str | None, vehicle: str | None
) -> Plan:
    """returnlogic's plan from where the recorded return started, with the given inputs."""
    if start is None:
        raise UsageError(
            f"{rec.path.name}: no Return in the recording (no RETURN/RTL mode or return "
            "phase), so there is no start to plan from"
        )
    from rtlctl.params.formats import profile_values

    chosen = parse_rule(rule) if rule is not None else Rule.SEED
    values, profile_vehicle = profile_values(profile) if profile else ({}, None)
    airframe = parse_airframe(vehicle) if vehicle else Airframe(profile_vehicle or "mc")
    return plan_return(
        distance_m=rec.distance_m[start],
        altitude_m=rec.alt_m[start],
        params=return_params_for(values, chosen, airframe),
        rule=chosen,
        airframe=airframe,
        in_fixed_wing=rec.vtol_fw[start],
    )
