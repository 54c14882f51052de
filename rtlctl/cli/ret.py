"""`rtlctl return` and `rtlctl watch`: parse, connect, hand over to rtlctl.flows.returning (and
.following, for `watch`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from rtlctl.base.errors import RtlctlError, UsageError
from rtlctl.base.inputs import MAX_DURATION_S, number_option
from rtlctl.base.selection import Selection, is_fleet
from rtlctl.cli.options import (
    DEFAULT_CONNECT,
    AllOpt,
    ConnectOpt,
    JsonOpt,
    SigningKeyFileOpt,
    SigningKeyOpt,
    SysidOpt,
    YesOpt,
)
from rtlctl.cli.root import app
from rtlctl.cli.runner import run_command
from rtlctl.cli.terrain_options import (
    AcceptTerrainOpt,
    TerrainMarginOpt,
    TerrainOpt,
    request_fields,
)
from rtlctl.core.returnlogic import PX4_RULES, Rule

if TYPE_CHECKING:
    from rtlctl.flows.return_request import ReturnRequest

# The rule names without importing the planner: it loads beside the connection (issue 17).
RULE_NAMES = tuple(r.value for r in PX4_RULES)

WatchTimeoutOpt = Annotated[
    float,
    typer.Option(
        "--timeout",
        "-t",
        callback=number_option("--timeout", 0.1, MAX_DURATION_S, "s"),
        help="Seconds to wait for the vehicle to be heard, and how long a lost link may stay "
        f"lost while watching before rtlctl gives up (exit 7); 0.1-{MAX_DURATION_S:g}.",
    ),
]
RecordOpt = Annotated[
    Path | None,
    typer.Option(
        "--record",
        help="Record every telemetry sample to FILE: *.csv for CSV, *.jsonl for JSON lines "
        "(flushed per line).",
    ),
]
RuleOpt = Annotated[
    str | None,
    typer.Option(
        "--rule",
        help=f"Return-altitude rule for the plan: {', '.join(RULE_NAMES)} (default: the PX4 "
        "release's own; for the fallback the seed page unless the release is known).",
    ),
]


def _parse_rule(text: str | None) -> Rule | None:
    if text is None:
        return None
    from rtlctl.core.planning import parse_rule

    return parse_rule(text)


def _json_error(as_json: bool, exc: RtlctlError) -> None:
    if as_json:
        record = {"event": "error", "exit_code": int(exc.exit_code), "message": exc.message}
        sys.stdout.write(json.dumps(record) + "\n")
        sys.stdout.flush()


WatchOpt = Annotated[
    bool, typer.Option("--watch", "-w", help="Watch the return live until it ends.")]
FallbackOpt = Annotated[
    str,
    typer.Option(
        "--fallback",
        help="auto: rtlctl flies the return offboard when the autopilot lacks Return or it "
        "never engages; never: refuse instead (exit 4); force: skip the autopilot's Return.",
    ),]
AcceptUnsafeDestinationOpt = Annotated[
    bool,
    typer.Option(
        "--accept-unsafe-destination",
        help="Send Return even when its destination is one PX4 cannot use (a rally point in "
        "frame 6, RTL_TYPE 2 with no mission): PX4 1.16 hovers or flies off.",
    ),]
RallyOpt = Annotated[
    str | None,
    typer.Option(
        "--rally",
        help="Rally points from FILE (YAML or QGC .plan) instead of the vehicle's, for an "
        "autopilot that cannot store them; the fallback flies to the closest.",
    ),]
SkipUnreadyOpt = Annotated[
    bool,
    typer.Option(
        "--skip-unready",
        help="With --all: return the vehicles that can, naming those that cannot (on the "
        "ground, no fix or home), instead of refusing the whole command.",
    ),]
SeparationOpt = Annotated[
    float | None,
    typer.Option(
        "--separation",
        help="With --all: stack the vehicles' return and hold altitudes at least M metres "
        "apart, hold them over home, land them one at a time lowest first, then restore "
        "every parameter changed; implies --watch (see `plan --all --separation M`).",
        callback=number_option("--separation", 0.5, 100.0, "m"),
    ),]


@app.command("return")
def return_cmd(
    watch: WatchOpt = False,
    fallback: FallbackOpt = "auto",
    rule: RuleOpt = None,
    timeout: WatchTimeoutOpt = 10.0,
    record: RecordOpt = None,
    json_out: JsonOpt = False,
    yes: YesOpt = False,
    accept_unsafe_destination: AcceptUnsafeDestinationOpt = False,
    rally: RallyOpt = None,
    terrain: TerrainOpt = None,
    terrain_margin: TerrainMarginOpt = None,
    accept_terrain: AcceptTerrainOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
    skip_unready: SkipUnreadyOpt = False,
    separation: SeparationOpt = None,
) -> None:
    """Trigger Return (after checking the vehicle can fly it) and optionally watch it live.

    Refuses, sending nothing, when the vehicle is on the ground, disarmed, or lacks a 3D GPS fix
    or home, or when Return's destination is one PX4 cannot use (a rally point stored in a frame
    other than 0/3, RTL_TYPE 2 with no mission) unless --accept-unsafe-destination or
    --fallback force. The watch measures against the destination PX4 picks (home, a rally
    point, the mission landing). Ctrl-C stops watching, never the vehicle.

    With --all (or several --sysid) every selected vehicle returns: if any cannot, nothing is
    sent to any of them (exit 4, each named) unless --skip-unready; with --all --yes a vehicle
    first heard after that, within a heartbeat period, is checked and sent Return on its own
    (or named, exit 4), never holding the others back; one table shows them all
    (JSON lines carry "sysid"); the exit code is the most serious vehicle's (143, 129, 130, 7,
    6, 5, 8, 4, 9, 3, 2, 1), 0 when all landed or hold as configured. --separation M
    deconflicts them.

    Exit codes: 0 landed at its destination or at home (or holding/circling there when
    RTL_LAND_DELAY is -1; without --watch: Return engaged), 2 bad input, 3 no vehicle, 4 refused
    (nothing sent; also an unsafe destination, or --terrain: a path that clears the ground by
    less than --terrain-margin, unless --accept-terrain), 5 the pilot took over, 6 another
    mode change or failsafe (or Return hovering in place), 7 link lost longer than --timeout,
    8 the return did not end in time, 10 returned but the --record file is incomplete, 130
    Ctrl-C (the vehicle continues; 143 SIGTERM, 129 SIGHUP alike).
    """
    from rtlctl.flows.return_request import ReturnRequest, check_request, parse_fallback

    async def body() -> int:
        try:
            req = ReturnRequest(
                connect_url=connect,
                timeout_s=timeout,
                watch=watch,
                fallback=parse_fallback(fallback),
                rule=_parse_rule(rule),
                record=record,
                as_json=json_out,
                yes=yes,
                accept_unsafe_destination=accept_unsafe_destination,
                rally_file=rally,
                **request_fields(terrain, terrain_margin, accept_terrain),
            )
            check_request(req, sys.stdin.isatty())
            selection = Selection.of(sysid, all_vehicles)
            return await _send_return(req, selection, terrain=bool(terrain),
                                      skip_unready=skip_unready, separation_m=separation)
        except RtlctlError as exc:
            _json_error(json_out, exc)
            raise

    run_command(body)


async def _send_return(
    req: ReturnRequest,
    selection: Selection,
    *,
    terrain: bool,
    skip_unready: bool,
    separation_m: float | None,
) -> int:
    """One vehicle's return or the fleet's. The flow module loads while the link comes up
    (issue 17): nothing that only informs may delay the trigger."""
    from rtlctl.base.preload import Preload
    from rtlctl.vehicle import connect as connect_vehicle

    connect, timeout = req.connect_url, req.timeout_s
    if is_fleet(selection) or separation_m is not None:
        if terrain:
            raise UsageError("--terrain checks one vehicle's return; drop --all/--sysid")
        from rtlctl.vehicle import connect_fleet

        fleet_flow = Preload("rtlctl.flows.fleetreturn")  # loads while listening
        # With --yes the fleet is chosen on evidence, as one vehicle is, and whoever is first
        # heard later in the heartbeat period is sent Return on its own; a stack (--separation)
        # and a question need everyone first.
        late = req.yes and separation_m is None
        async with connect_fleet(connect, timeout, selection, step_aside=False,
                                 stragglers=late) as fleet:
            return int(await (await fleet_flow.module()).return_vehicles(
                req, list(fleet), skip_unready=skip_unready, separation_m=separation_m,
                stragglers=fleet.stragglers() if late else None))
    if skip_unready:
        raise UsageError("--skip-unready is for --all (or several --sysid)")
    flow = Preload("rtlctl.flows.returning")  # loads while MAVSDK connects (issue 17)
    async with connect_vehicle(connect, timeout, selection, step_aside=False) as vehicle:
        return int(await (await flow.module()).run_return(req, vehicle))


@app.command("watch")
def watch_cmd(
    rule: RuleOpt = None,
    timeout: WatchTimeoutOpt = 10.0,
    record: RecordOpt = None,
    json_out: JsonOpt = False,
    terrain: TerrainOpt = None,
    terrain_margin: TerrainMarginOpt = None,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
) -> None:
    """Attach to a flight: follow a return under way, or wait for one to start, to its end.

    Sends nothing to the vehicle. With --all (or several --sysid): every selected vehicle, in
    one table (JSON lines carry "sysid"), exit code the most serious vehicle's. Exit codes as
    for `return --watch`.
    """
    from rtlctl.flows.following import run_watch
    from rtlctl.flows.return_request import ReturnRequest, check_request
    from rtlctl.vehicle import connect as connect_vehicle

    async def body() -> int:
        try:
            req = ReturnRequest(
                connect_url=connect,
                timeout_s=timeout,
                watch=True,
                rule=_parse_rule(rule),
                record=record,
                as_json=json_out,
                yes=True,
                **request_fields(terrain, terrain_margin),
            )
            check_request(req, True)
            selection = Selection.of(sysid, all_vehicles)
            if is_fleet(selection):
                if terrain:
                    raise UsageError("--terrain watches one vehicle's return; drop --all/--sysid")
                from rtlctl.flows.fleetreturn import watch_fleet

                return await watch_fleet(req, selection)
            async with connect_vehicle(connect, timeout, selection) as vehicle:
                return await run_watch(req, vehicle)
        except RtlctlError as exc:
            _json_error(json_out, exc)
            raise

    run_command(
        body, interrupted_message="stopped watching (Ctrl-C); nothing was sent to the vehicle."
    )
