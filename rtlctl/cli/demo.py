"""`rtlctl demo`: fly the whole workflow on the bundled simulator (the README's Quick start)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rtlctl.cli.options import JsonOpt
from rtlctl.cli.root import app
from rtlctl.cli.runner import run_command
from rtlctl.flows.demo import DEFAULT_PROFILE, DEFAULT_SPEEDUP, DemoRequest, run_demo


@app.command("demo")
def demo_cmd(
    profile: Annotated[
        Path, typer.Option("--profile", help="Return profile to apply before the return.")
    ] = DEFAULT_PROFILE,
    speedup: Annotated[
        float, typer.Option("--speedup", help="Simulator physics speed, × real time (1–50).")
    ] = DEFAULT_SPEEDUP,
    record: Annotated[
        Path | None, typer.Option("--record", help="Record the return to FILE (*.csv, *.jsonl).")
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """Start a simulated PX4 quad in-process, take off, fly out, apply the profile, trigger
    Return and watch it to touchdown — in under a minute, on loopback only.

    Exit codes as for `return --watch` (0: landed at home).
    """
    req = DemoRequest(profile=profile, speedup=speedup, as_json=json_out, record=record)
    run_command(lambda: run_demo(req), interrupted_message="demo stopped (Ctrl-C).")
