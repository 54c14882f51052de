"""`rtlctl sim`: run the bundled simulated PX4 until Ctrl-C; stdin takes fault-hook commands."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from typing import Annotated

import typer

from rtlctl.cli import app
from rtlctl.errors import ExitCode


def _stdin_loop(sim: object, done: threading.Event) -> None:
    from rtlctl.sim import Simulator

    assert isinstance(sim, Simulator)
    for line in sys.stdin:
        if not line.strip():
            continue
        reply = sim.control(line)
        sim.log(reply)
    done.set()  # stdin closed: keep running (a parent may just not talk to us)


@app.command("sim")
def sim_command(
    vehicle: Annotated[
        str, typer.Option("--vehicle", help="mc (quad), fw (plane) or vtol (standard VTOL).")
    ] = "mc",
    home: Annotated[
        str | None, typer.Option("--home", help="Home as LAT,LON,ALT_AMSL (default PX4 SITL's).")
    ] = None,
    start: Annotated[
        str | None,
        typer.Option("--start", help="Spawn airborne, armed, holding at N,E,UP metres from home."),
    ] = None,
    no_rtl: Annotated[
        bool, typer.Option("--no-rtl", help="An autopilot without Return: Return → UNSUPPORTED.")
    ] = False,
    no_gps: Annotated[bool, typer.Option("--no-gps", help="No GPS: no position, no home.")] = False,
    speedup: Annotated[float, typer.Option("--speedup", help="Physics N× real time.")] = 1.0,
    loss: Annotated[
        float, typer.Option("--loss", help="Drop this fraction of packets in each direction.")
    ] = 0.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the packet-loss draw.")] = 1,
    latency: Annotated[
        float, typer.Option("--latency", help="One-way delay on every packet, milliseconds.")
    ] = 0.0,
    gcs_port: Annotated[
        list[int] | None,
        typer.Option("--gcs-port", help="Ground-station UDP port on 127.0.0.1 (repeatable)."),
    ] = None,
    sysid: Annotated[int, typer.Option("--sysid", help="MAVLink system id.")] = 1,
    px4_version: Annotated[
        str, typer.Option("--px4-version", help="PX4 release to emulate: 1.11, 1.13, 1.15, 1.16.")
    ] = "1.16",
    params_file: Annotated[
        Path | None,
        typer.Option("--params-file", help="JSON file: parameters persist across restarts."),
    ] = None,
) -> None:
    """Run a simulated PX4 vehicle on 127.0.0.1 until Ctrl-C.

    Type on stdin: sticks, cut-link SECONDS, battery-critical, battery PERCENT,
    gps FIX SATS HDOP, refuse-next-param [NAME], clear-home, state, param NAME, stats.
    """
    from rtlctl.sim import SimConfig, Simulator
    from rtlctl.sim.config import DEFAULT_GCS_PORT, DEFAULT_HOME, parse_triple

    try:
        cfg = SimConfig(
            vehicle=vehicle,
            home=parse_triple(home, "--home") if home else DEFAULT_HOME,
            start=parse_triple(start, "--start") if start else None,
            no_rtl=no_rtl,
            no_gps=no_gps,
            speedup=speedup,
            loss=loss,
            seed=seed,
            latency_ms=latency,
            gcs_ports=tuple(gcs_port) if gcs_port else (DEFAULT_GCS_PORT,),
            sysid=sysid,
            px4_version=px4_version,
            params_file=params_file,
        )
        cfg.validate()
        sim = Simulator(cfg)
    except ValueError as exc:
        typer.echo(f"rtlctl: {exc}", err=True)
        raise typer.Exit(int(ExitCode.USAGE)) from None
    except OSError as exc:
        typer.echo(f"rtlctl: cannot open the simulator's sockets: {exc}", err=True)
        raise typer.Exit(int(ExitCode.USAGE)) from None

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    sim.start()
    stdin_done = threading.Event()
    threading.Thread(target=_stdin_loop, args=(sim, stdin_done), daemon=True).start()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not abort the stop
        sim.stop()
    raise typer.Exit(0)
