"""`rtlctl plan`: the return the vehicle will fly from here (or from --from, offline)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from typing import TYPE_CHECKING, Annotated

import typer

from rtlctl.base.errors import ExitCode, UsageError
from rtlctl.base.inputs import given, number_option
from rtlctl.base.selection import Selection
from rtlctl.base.waypoints import RallyPoint
from rtlctl.cli.options import (
    DEFAULT_CONNECT,
    AllOpt,
    ConnectOpt,
    JsonOpt,
    SigningKeyFileOpt,
    SigningKeyOpt,
    SysidOpt,
    TimeoutOpt,
)
from rtlctl.cli.root import app
from rtlctl.cli.runner import echo_lines, run_command
from rtlctl.cli.terrain_options import TerrainMarginOpt, TerrainOpt, terrain_check
from rtlctl.core.destination import GeoPoint
from rtlctl.core.planning import (
    Places,
    PlanReport,
    build_report,
    parse_airframe,
    parse_from,
    parse_rule,
    report_from_snapshot,
    report_to_dict,
    start_from_offset,
)
from rtlctl.core.returnlogic import Airframe, Rule, offset_deg
from rtlctl.ui.planview import render

if TYPE_CHECKING:
    from rtlctl.core.terrain import TerrainReport

# Offline, when neither --home nor a .plan's plannedHomePosition says where home is and the
# files give points only from home, any home gives the same plan; PX4 SITL's is as good as any.
NOMINAL_HOME = (47.397742, 8.545594, 488.0)


def parse_home(text: str) -> tuple[float, float, float]:
    """`--home LAT,LON,ALT_AMSL` → floats, or a one-line UsageError."""
    try:
        lat, lon, alt = (float(p) for p in text.split(","))
    except ValueError:
        raise UsageError(
            f"--home {text!r}: expected LAT,LON,ALT_AMSL, e.g. --home 47.3977,8.5456,488"
        ) from None
    if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt)):
        raise UsageError(f"--home {text!r}: latitude within ±90, longitude ±180, finite altitude")
    return lat, lon, alt


def offline_places(
    start: tuple[float, float, float],
    rally: str | None,
    mission: str | None,
    home_text: str | None,
    terrain: bool = False,
) -> Places | None:
    """Home, the vehicle and the files' rally points and mission, for an offline plan (and, for
    --terrain, where home is on the map)."""
    if rally is None and mission is None and not (terrain and home_text):
        return None
    from rtlctl.rally.files import load_mission, read_rally_file
    from rtlctl.rally.validate import load_rally_points

    home = parse_home(home_text) if home_text else None
    if home is None:
        for path in (p for p in (rally, mission) if p is not None and p.endswith(".plan")):
            planned = planned_home_of(path)
            if planned is not None:
                home = planned
                break
    points: tuple[RallyPoint, ...] = ()
    if rally is not None:
        spec = read_rally_file(rally)
        absolute = any(not s.needs_home for s in spec.specs)
        if home is None and absolute:
            raise UsageError(
                f"--rally {rally} gives rally points by latitude/longitude: say where home is "
                "with --home LAT,LON,ALT_AMSL (or use a .plan with a planned home position)"
            )
        points = load_rally_points(rally, home or NOMINAL_HOME)
    loaded = load_mission(mission) if mission is not None else None
    if home is None and loaded is not None and any(
        i.lat_deg or i.lon_deg for i in loaded.items
    ):
        raise UsageError(
            f"--mission {mission}: say where home is with --home LAT,LON,ALT_AMSL (the .plan "
            "has no planned home position)"
        )
    h = home or NOMINAL_HOME
    lat, lon = offset_deg(h[0], h[1], start[0], start[1])
    return Places(
        home=GeoPoint(*h),
        vehicle=GeoPoint(lat, lon, h[2] + start[2]),
        rally_points=points,
        mission=loaded,
    )


def planned_home_of(path: str) -> tuple[float, float, float] | None:
    """A QGC .plan's mission.plannedHomePosition, if it has one."""
    from rtlctl.base.inputs import loads_json, read_text_file

    try:
        data = loads_json(read_text_file(path, "--mission", "pass a QGC .plan file"))
    except (UsageError, ValueError):
        return None  # the loaders report what is wrong with the file
    mission = data.get("mission") if isinstance(data, dict) else None
    raw = mission.get("plannedHomePosition") if isinstance(mission, dict) else None
    if isinstance(raw, list) and len(raw) == 3 and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in raw
    ):
        return float(raw[0]), float(raw[1]), float(raw[2])
    return None


def offline_report(
    from_text: str,
    rule: Rule | None,
    profile: str | None,
    vehicle: str | None,
    in_fw: bool,
    rally: str | None = None,
    mission: str | None = None,
    home: str | None = None,
    terrain: bool = False,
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
        places=offline_places((north, east, up), rally, mission, home, terrain),
    )


async def online_report(
    url: str,
    timeout_s: float,
    rule: Rule | None,
    profile: str | None,
    selection: Selection | None = None,
) -> PlanReport:
    from rtlctl.core.autopilots import Command, require
    from rtlctl.core.planning import rtl_type_of
    from rtlctl.flows.gather import facts_from_info, read_plan_params, read_stored_places
    from rtlctl.params.formats import profile_values
    from rtlctl.vehicle import connect

    values = profile_values(profile)[0] if profile else None
    async with connect(url, timeout_s, selection) as vehicle:
        info = await vehicle.info()
        require(info, Command.PLAN)
        await vehicle.wait_for_telemetry(timeout_s=min(timeout_s, 3.0))
        params = await read_plan_params(vehicle, info, timeout_s)
        stored = await read_stored_places(vehicle, info.autopilot, timeout_s,
                                          rtl_type=rtl_type_of(params))
        snap = vehicle.snapshot()
        report = report_from_snapshot(
            snap, facts_from_info(info, snap), params, profile_params=values, rule_override=rule,
            rally_points=stored.rally_points, mission=stored.mission,
        )
        return replace(report, notes=(*report.notes, *stored.notes))


def show(report: PlanReport, as_json: bool, fallback: bool,
         terrain: TerrainReport | None = None) -> None:
    if as_json:
        doc = report_to_dict(report)
        if terrain is not None:
            from rtlctl.core.terrain import terrain_to_dict

            doc["terrain"] = terrain_to_dict(terrain)
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
        sys.stdout.flush()
    else:
        echo_lines(render(report, fallback=fallback))
        if terrain is not None:
            from rtlctl.ui.terrainview import terrain_lines

            flown = replace(report, plan=report.fallback_plan) if fallback else report
            echo_lines(terrain_lines(terrain, flown))


async def _separation_schedule(
    url: str,
    timeout_s: float,
    rule: Rule | None,
    selection: Selection,
    separation_m: float,
    as_json: bool,
) -> int:
    """`plan --all --separation M`: the stack, read-only; exit 4 when it cannot be met."""
    from rtlctl.flows.fleetreturn import schedule_for, schedule_lines, schedule_record
    from rtlctl.flows.fleetwatch import unready
    from rtlctl.flows.returning import ReturnRequest
    from rtlctl.vehicle import connect_fleet

    req = ReturnRequest(connect_url=url, timeout_s=timeout_s, rule=rule)
    async with connect_fleet(url, timeout_s, selection) as fleet:
        vehicles = list(fleet)
        waiting = await unready(vehicles, timeout_s)
        airborne = [v for v in vehicles if v.sysid not in waiting]
        schedule = await schedule_for(airborne, req, separation_m)
    if as_json:
        record = schedule_record(schedule) | {
            "not_returning": {str(s): why for s, why in sorted(waiting.items())}
        }
        echo_lines([json.dumps(record, allow_nan=False)])
    else:
        echo_lines(schedule_lines(schedule))
        echo_lines([f"  not in the stack: sysid {s}: {why}" for s, why in sorted(waiting.items())])
    return 0 if schedule.ok else int(ExitCode.REFUSED)


RuleOpt = Annotated[
    str | None,
    typer.Option(
        "--rule",
        help="seed, px4-1.11, px4-1.13, px4-1.15 or px4-1.16. Default: the vehicle's PX4 "
        "release (online), else the seed page.",
    ),
]
FromOpt = Annotated[
    str | None,
    typer.Option(
        "--from",
        help="Plan offline from NORTH,EAST,UP metres relative to home (no vehicle needed).",
    ),
]
ProfileOpt = Annotated[
    str | None,
    typer.Option(
        "--profile",
        help="Parameter file (YAML, QGC .params, MAVProxy). Offline: the parameters; "
        "online: for the names the vehicle lacks.",
    ),
]
VehicleOpt = Annotated[
    str | None, typer.Option("--vehicle", help="Offline: mc, fw or vtol (default mc).")
]
InFwOpt = Annotated[
    bool, typer.Option("--in-fw", help="Offline VTOL: flying as a plane when Return starts.")
]
FallbackOpt = Annotated[
    bool, typer.Option("--fallback", help="Show what rtlctl's offboard fallback would fly.")
]
RallyOpt = Annotated[
    str | None,
    typer.Option(
        "--rally",
        help="Offline: rally points from FILE (rtlctl YAML or QGC .plan) for the "
        "destination PX4 would pick.",
    ),
]
MissionOpt = Annotated[
    str | None,
    typer.Option(
        "--mission", help="Offline: the mission (QGC .plan) whose landing Return may use."
    ),
]
HomeOpt = Annotated[
    str | None,
    typer.Option(
        "--home",
        help="Offline: LAT,LON,ALT_AMSL of home, for files that give lat/lon (default: the "
        ".plan's planned home).",
    ),
]
SeparationOpt = Annotated[
    float | None,
    typer.Option(
        "--separation",
        help="With --all: the deconflicted schedule `return --all --separation M` would "
        "fly — each vehicle's return and hold altitudes, stacked at least M metres apart, "
        "the parameters it would upload, the landing order (read-only).",
        callback=number_option("--separation", 0.5, 100.0, "m"),
    ),
]


@app.command("plan")
def plan_command(
    rule: RuleOpt = None,
    from_: FromOpt = None,
    profile: ProfileOpt = None,
    vehicle: VehicleOpt = None,
    in_fw: InFwOpt = False,
    fallback: FallbackOpt = False,
    rally: RallyOpt = None,
    mission: MissionOpt = None,
    home: HomeOpt = None,
    terrain: TerrainOpt = None,
    terrain_margin: TerrainMarginOpt = None,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    as_json: JsonOpt = False,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
    separation: SeparationOpt = None,
) -> None:
    """The return the vehicle would fly if Return started now: altitude and rule, phases, time.

    Online it reads the vehicle's position, home, release and parameters, and the rally points
    and mission when RTL_TYPE reads them (nothing is written); it names the destination PX4
    will pick (home, a rally point, the mission landing) and why, and warns about destinations
    PX4 cannot use. Offline (--from) it needs no vehicle: parameters come from --profile, the rest
    from the rule's PX4 defaults (the plan lists which); --rally/--mission add the files'
    destinations (RTL_TYPE from the profile, default 0).

    \b
    Examples:
      rtlctl plan
      rtlctl plan --json
      rtlctl plan --from 150,0,20 --profile examples/profiles/default.yaml --rule px4-1.16
      rtlctl plan --from 400,0,60 --vehicle vtol --in-fw --rule px4-1.15
      rtlctl plan --from 150,0,20 --rally rally.plan --rule px4-1.16

    \b
    With --all --separation M: the deconflicted schedule of `return --all --separation M`
    (each vehicle's stacked return and hold altitude, the parameters it would upload, the
    landing order); exit 4 when the stack cannot be met.

    \b
    With --terrain FILE (GeoTIFF in any CRS, SRTM .hgt, several files or a directory of
    tiles): the least clearance over the ground along the return, where, and the smallest
    return altitude that clears terrain + --terrain-margin (offline, say --home).

    \b
    Exit codes: 0 shown; 2 bad option, profile, rally, mission or DEM file; 3 no vehicle;
    4 no position or home yet (wait for GPS, or plan offline with --from).
    """

    async def body() -> int:
        chosen = parse_rule(rule) if rule is not None else None
        given(profile, "--profile", "examples/profiles/default.yaml")
        if from_ is None:
            _refuse_offline_options(vehicle, in_fw, rally, mission, home)
            selection = Selection.of(sysid, all_vehicles)
            if separation is not None:
                if terrain:
                    raise UsageError("--terrain checks one vehicle's return; drop --separation")
                return await _separation_schedule(connect, timeout, chosen, selection, separation,
                                                  as_json)
            report = await online_report(connect, timeout, chosen, profile, selection)
        else:
            if separation is not None:
                raise UsageError("--separation plans a fleet online: drop --from, add --all")
            report = offline_report(from_, chosen, profile, vehicle, in_fw, rally, mission, home,
                                    terrain is not None)
        flown = replace(report, plan=report.fallback_plan) if fallback else report
        show(report, as_json, fallback, terrain_check(flown, terrain, terrain_margin))
        return 0

    run_command(body)


def _refuse_offline_options(
    vehicle: str | None, in_fw: bool, rally: str | None, mission: str | None, home: str | None
) -> None:
    """Online the vehicle says what it is and has its own rally points and mission: an offline
    option there would be silently ignored, so it is a usage error (exit 2) instead."""
    if vehicle is not None or in_fw:
        raise UsageError(
            "--vehicle/--in-fw are for offline plans; add --from N,E,UP (online, the "
            "vehicle says what it is)"
        )
    if rally is not None or mission is not None or home is not None:
        raise UsageError(
            "--rally/--mission/--home are for offline plans; add --from N,E,UP (online, "
            "rtlctl reads the vehicle's own rally points and mission)"
        )
