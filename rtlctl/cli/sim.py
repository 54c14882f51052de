"""`rtlctl sim`: run the bundled simulated PX4 until Ctrl-C; stdin takes fault-hook commands."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rtlctl.base.errors import ExitCode, UsageError
from rtlctl.cli.options import SigningKeyFileOpt, SigningKeyOpt
from rtlctl.cli.root import app

if TYPE_CHECKING:
    from rtlctl.sim import Simulator
    from rtlctl.sim.fleet import FleetSimulator


def _stdin_loop(sim: Any, done: threading.Event) -> None:
    for line in sys.stdin:
        if not line.strip():
            continue
        reply = sim.control(line)
        sim.log(reply)
    done.set()  # stdin closed: keep running (a parent may just not talk to us)


def _sim_key(active: Any) -> bytes | None:
    try:
        key = active()
    except UsageError as exc:
        raise ValueError(exc.message) from None
    return key.secret if key is not None else None


SimVehicleOpt = Annotated[
    str,
    typer.Option("--vehicle", metavar="mc|fw|vtol", help="Quad, plane or standard VTOL."),]
SimHomeOpt = Annotated[
    str | None,
    typer.Option(
        "--home", metavar="LAT,LON,ALT_AMSL",
        help="Home position. [default: PX4 SITL's, 47.397742,8.545594,488]",
    ),]
SimStartOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--start", metavar="N,E,UP",
        help="Spawn airborne, armed and holding this many metres north, east and up from "
        "home (default: on the ground at home, disarmed). With --fleet: once (every "
        "vehicle, from its own home) or once per vehicle, in system-id order.",
    ),]
SimFleetOpt = Annotated[
    int,
    typer.Option(
        "--fleet", metavar="N",
        help="Simulate N independent vehicles (system ids --sysid .. --sysid+N-1, homes "
        "on a 5 m grid) on the same ports; control lines then take '@ID COMMAND' "
        "('@* COMMAND' for all; without '@' the first vehicle).",
    ),]
SimSpreadOpt = Annotated[
    str | None,
    typer.Option(
        "--spread", metavar="random:R|ring:R",
        help="With --fleet: start every vehicle airborne, at random within R metres of its "
        "home (20-40 m up; repeatable with --seed) or evenly on a ring of radius R (30 m up).",
    ),]
SimVtolModeOpt = Annotated[
    str,
    typer.Option(
        "--vtol-mode", metavar="mc|fw",
        help="With --vehicle vtol and --start: spawn flying as a multicopter (mc) or as a "
        "plane at trim airspeed (fw), e.g. to try a fixed-wing Return that transitions "
        "before landing.",
    ),]
SimNoRtlOpt = Annotated[
    bool,
    typer.Option(
        "--no-rtl", help="An autopilot without Return: Return requests get UNSUPPORTED."
    ),]
SimNoGpsOpt = Annotated[
    bool, typer.Option("--no-gps", help="No GPS fix: no position, no home.")]
SimSpeedupOpt = Annotated[
    float,
    typer.Option(
        "--speedup", metavar="N",
        help="Physics N× real time (telemetry rates stay in wall time), 0 < N ≤ 1000.",
    ),]
SimHeartbeatHzOpt = Annotated[
    float,
    typer.Option(
        "--heartbeat-hz", metavar="HZ",
        help="HEARTBEATs per wall second (default 1). PX4 SITL at PX4_SIM_SPEED_FACTOR N "
        "sends N: --speedup 4 --heartbeat-hz 4 is such a SITL.",
    ),]
SimLossOpt = Annotated[
    float,
    typer.Option(
        "--loss", metavar="P", help="Drop this fraction of packets in each direction, [0, 1)."
    ),]
SimSeedOpt = Annotated[
    int, typer.Option("--seed", metavar="S", help="Seed of the --loss draw (repeatable runs).")]
SimLatencyOpt = Annotated[
    float,
    typer.Option(
        "--latency", metavar="MS", help="One-way delay on every packet, milliseconds."
    ),]
SimGcsPortOpt = Annotated[
    list[int] | None,
    typer.Option(
        "--gcs-port", metavar="PORT",
        help="Send to ground station 127.0.0.1:PORT and obey it; repeat for several at "
        "once. [default: 14540]",
    ),]
SimSysidOpt = Annotated[
    int, typer.Option("--sysid", metavar="ID", help="MAVLink system id, 1-255.")]
SimPx4VersionOpt = Annotated[
    str,
    typer.Option(
        "--px4-version", "--px4-release", metavar="1.11|1.13|1.15|1.16|1.18",
        help="PX4 release to emulate (its Return rule, parameters and version); 1.18 is "
        "PX4 main after 1.18: rally points read back in frame 6/5, RTL_TYPE 0-5, no "
        "COM_RC_OVERRIDE.",
    ),]
SimAutopilotOpt = Annotated[
    str,
    typer.Option(
        "--autopilot", metavar="px4|ardupilot",
        help="Which autopilot to emulate: PX4 (--px4-version) or ArduCopter 4.6.3 (its "
        "modes, parameters with C-cast encoding, RTL rule; quad only).",
    ),]
SimStreamOpt = Annotated[
    str | None,
    typer.Option(
        "--stream", metavar="onboard|normal|light",
        help="Stream rates: onboard = PX4's API link (~400 messages/s: ATTITUDE 100 Hz, "
        "position 50 Hz, ...), normal = PX4 SITL's ground-station link (~370 messages/s), "
        "light = the sim's own (~44 messages/s). [default: onboard on port 14540 with one "
        "vehicle, else light]",
    ),]
SimParamsFileOpt = Annotated[
    Path | None,
    typer.Option(
        "--params-file", metavar="FILE",
        help="JSON file the parameters are loaded from and saved to, so they persist "
        "across restarts (default: every start boots with the airframe's defaults).",
    ),]
SimTerrainOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--terrain", metavar="FILE",
        help="The ground is this elevation model (GeoTIFF, SRTM .hgt, a directory of "
        "tiles): home sits on it, landings end on it, flying into it is a terrain collision.",
    ),]


@app.command("sim")
def sim_command(
    vehicle: SimVehicleOpt = "mc",
    home: SimHomeOpt = None,
    start: SimStartOpt = None,
    fleet: SimFleetOpt = 1,
    spread: SimSpreadOpt = None,
    vtol_mode: SimVtolModeOpt = "mc",
    no_rtl: SimNoRtlOpt = False,
    no_gps: SimNoGpsOpt = False,
    speedup: SimSpeedupOpt = 1.0,
    heartbeat_hz: SimHeartbeatHzOpt = 1.0,
    loss: SimLossOpt = 0.0,
    seed: SimSeedOpt = 1,
    latency: SimLatencyOpt = 0.0,
    gcs_port: SimGcsPortOpt = None,
    sysid: SimSysidOpt = 1,
    px4_version: SimPx4VersionOpt = "1.16",
    autopilot: SimAutopilotOpt = "px4",
    stream: SimStreamOpt = None,
    params_file: SimParamsFileOpt = None,
    terrain: SimTerrainOpt = None,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
) -> None:
    """Run a simulated PX4 (or, with --autopilot ardupilot, ArduCopter) on 127.0.0.1 until
    Ctrl-C.

    It prints how to connect, then a line per mode, phase, command and parameter write.
    Type fault hooks on its stdin (one reply line each): sticks, cut-link SECONDS,
    battery-critical, battery PERCENT, gps FIX SATS HDOP, refuse-next-param [NAME],
    hold-next-param [NAME] (that PARAM_SET and every parameter message after it wait for
    release-params),
    clear-home, state, param NAME [VALUE], stats. With --fleet, prefix a line with @ID for
    one vehicle (`@3 sticks`) or @* for all; without a prefix it goes to the first vehicle.
    Fleet log lines start with @ID.

    Example, in two terminals:

      rtlctl sim --vehicle fw --start 300,0,40 --speedup 5

      rtlctl status

    ArduCopter: rtlctl sim --autopilot ardupilot --start 150,0,20 (hooks as above, plus
    lie-next-param [NAME] [STORED]: the next write echoes the value asked for while the
    vehicle keeps STORED or its old value).

    A fleet: rtlctl sim --fleet 10 --spread random:300 --seed 4, then rtlctl status --all.

    Terrain: rtlctl sim --terrain dem.tif --start 1000,0,40 — the DEM is the ground; a vehicle
    that flies into it logs "terrain collision", stops and disarms (PX4's "Critical failure
    detected: lockdown").
    With --signing-key the vehicle signs what it sends and ignores every message not signed
    with the key (as ArduPilot does once a key is set); it logs each one it rejects.

    Exit codes: 0 stopped by Ctrl-C (or SIGTERM); 2 bad option, --params-file or port.
    """
    sim = _build_sim(
        vehicle=vehicle, home=home, start=start, fleet=fleet, spread=spread, vtol_mode=vtol_mode,
        no_rtl=no_rtl, no_gps=no_gps, speedup=speedup, heartbeat_hz=heartbeat_hz, loss=loss,
        seed=seed, latency=latency, gcs_port=gcs_port, sysid=sysid, px4_version=px4_version,
        autopilot=autopilot, stream=stream, params_file=params_file, terrain=terrain,
    )
    _run_until_stopped(sim)
    raise typer.Exit(0)


def _build_sim(
    *, vehicle: str, home: str | None, start: list[str] | None, fleet: int, spread: str | None,
    vtol_mode: str, no_rtl: bool, no_gps: bool, speedup: float, heartbeat_hz: float,
    loss: float, seed: int, latency: float, gcs_port: list[int] | None, sysid: int,
    px4_version: str, autopilot: str, stream: str | None, params_file: Path | None,
    terrain: list[str] | None,
) -> Simulator | FleetSimulator:
    """The options checked and turned into one simulator or a fleet; a bad option (or a port
    in use) is one line and exit 2, never a traceback."""
    from rtlctl.base.signingkey import active
    from rtlctl.sim import SimConfig, Simulator
    from rtlctl.sim.config import DEFAULT_GCS_PORT, DEFAULT_HOME, parse_triple
    from rtlctl.sim.fleet import FleetSimulator, parse_spread, vehicle_configs

    try:
        starts = [parse_triple(s, "--start") for s in start or []]
        if fleet == 1 and spread is None and len(starts) > 1:
            raise ValueError("--start given more than once: that needs --fleet N")
        ground = None
        if terrain:
            from rtlctl.sim.terrain import check_starts, home_on_ground, open_ground

            ground = open_ground(terrain)
        home_at = parse_triple(home, "--home") if home is not None else DEFAULT_HOME
        if ground is not None:
            home_at = home_on_ground(home_at, ground)
            check_starts(starts, home_at, ground)
        cfg = SimConfig(
            vehicle=vehicle,
            home=home_at,
            ground=ground,
            start=starts[0] if starts else None,
            vtol_mode=vtol_mode.strip().lower(),
            no_rtl=no_rtl,
            no_gps=no_gps,
            speedup=speedup,
            heartbeat_hz=heartbeat_hz,
            loss=loss,
            seed=seed,
            latency_ms=latency,
            gcs_ports=tuple(gcs_port) if gcs_port else (DEFAULT_GCS_PORT,),
            sysid=sysid,
            px4_version=px4_version,
            params_file=params_file,
            autopilot=autopilot.strip().lower(),
            signing_key=_sim_key(active),
            stream=stream.strip().lower() if stream is not None else None,
        )
        cfg.validate()
        if fleet == 1 and spread is None:
            return Simulator(cfg)
        spread_form = parse_spread(spread) if spread is not None else None
        return FleetSimulator(vehicle_configs(cfg, fleet, starts, spread_form))
    except ValueError as exc:
        typer.echo(f"rtlctl: {exc}", err=True)
        raise typer.Exit(int(ExitCode.USAGE)) from None
    except OSError as exc:
        typer.echo(f"rtlctl: cannot open the simulator's sockets: {exc}", err=True)
        raise typer.Exit(int(ExitCode.USAGE)) from None



def _run_until_stopped(sim: Simulator | FleetSimulator) -> None:
    """Run until SIGINT or SIGTERM; the fault hooks come in on stdin meanwhile."""
    stop = threading.Event()
    # Set both handlers explicitly: a shell script's background job (`rtlctl sim &`) inherits
    # SIGINT *ignored*, and Python then never raises KeyboardInterrupt, so one `kill -INT` (or
    # Ctrl-C after `fg`) left the sim running.
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, lambda *_: stop.set())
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
        # Put back what the process had: run in-process (tests, scripts), an ignored SIGINT
        # left behind is inherited by every program the process starts afterwards.
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
