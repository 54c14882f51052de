"""`rtlctl status`: who the vehicle is, where it is, and the RTL parameters it will use.

Fast on purpose: it reads only the RTL parameters (not the whole list) and waits at most
TELEMETRY_WAIT_S for the first position/battery/GPS so the values are not empty.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

import typer

from rtlctl.base.selection import Selection, is_fleet
from rtlctl.base.snapshot import GeoPoint, Snapshot, fix_name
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
from rtlctl.cli.runner import run_command
from rtlctl.core.autopilots import PX4, autopilot_for, describe
from rtlctl.core.returnlogic import haversine_m

if TYPE_CHECKING:  # rich loads when a table is drawn, not for `rtlctl --help`
    from rich.console import Console

    from rtlctl.vehicle import Vehicle, VehicleInfo

TELEMETRY_WAIT_S = 2.0
STATUS_PARAMS: tuple[str, ...] = PX4.status_param_names  # also for an unknown autopilot
SCHEMA_VERSION = 1

def _point(p: GeoPoint | None) -> dict[str, float] | None:
    if p is None:
        return None
    return {"lat_deg": p.lat_deg, "lon_deg": p.lon_deg, "alt_amsl_m": round(p.alt_amsl_m, 2)}


def _round(v: float | None, nd: int = 1) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, nd)


def build_report(
    url: str,
    info: VehicleInfo,
    snap: Snapshot,
    params: dict[str, dict[str, Any]],
    missing: list[str],
    custom_mode: int | None = None,
) -> dict[str, Any]:
    """The --json document (schema in the README); the table renders the same dict. The mode
    is the autopilot's own name when it has its own (ArduCopter: LOITER, GUIDED), else rtlctl's
    (PX4's), so it reads as the vehicle's own ground station shows it."""
    family = autopilot_for(info.autopilot)
    own_mode = (family.own_mode_name(custom_mode)
                if family is not None and custom_mode is not None else None)
    distance = None
    if snap.position is not None and snap.home is not None:
        distance = haversine_m(
            snap.position.lat_deg, snap.position.lon_deg, snap.home.lat_deg, snap.home.lon_deg
        )
    return {
        "schema": SCHEMA_VERSION,
        "connect": url,
        "vehicle": {
            "sysid": info.sysid,
            "type": info.vehicle_type,
            "mav_type": info.mav_type,
            "autopilot": info.autopilot,
            "firmware": describe(info),
            "flight_sw_version": info.flight_sw_version,
            "release": info.release,
        },
        "state": {
            "connected": snap.connected,
            "mode": own_mode if own_mode is not None else snap.flight_mode.value,
            "armed": snap.armed,
            "in_air": snap.in_air,
            "landed_state": snap.landed_state.value,
            "vtol_state": snap.vtol_state.value,
            "heartbeat_age_s": _round(snap.heartbeat_age_s, 2),
        },
        "position": _point(snap.position),
        "alt_rel_m": _round(snap.alt_rel_m, 2),
        "home": _point(snap.home),
        "distance_to_home_m": _round(distance, 1),
        "battery": {
            "percent": _round(snap.battery_percent, 0),
            "voltage_v": _round(snap.battery_voltage_v, 2),
        },
        "gps": {
            "fix_type": snap.gps_fix_type,
            "fix": fix_name(snap.gps_fix_type),
            "satellites": snap.satellites,
            "hdop": _round(snap.hdop, 2),
        },
        "rtl_params": params,
        "rtl_params_missing": missing,
    }


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v}{unit}"


def signing_line(signing: dict[str, Any] | None) -> str:
    """What the signing relay let through and dropped on this link (no key: 'off')."""
    if not signing or not signing["signing"]:
        return "off (no signing key given)"
    return (
        f"on: {signing['accepted']} signed messages accepted; dropped "
        f"{signing['dropped_unsigned']} unsigned, {signing['dropped_bad_signature']} wrongly "
        f"signed, {signing['dropped_replayed']} replayed"
    )


def _fmt_point(p: dict[str, float] | None) -> str:
    if p is None:
        return "—"
    return f"{p['lat_deg']:.7f}, {p['lon_deg']:.7f}, {p['alt_amsl_m']:.1f} m AMSL"


def render_table(report: dict[str, Any], console: Console) -> None:
    from rich.table import Table

    v, s = report["vehicle"], report["state"]
    table = Table(title=f"rtlctl status — {report['connect']}", show_header=False)
    table.add_column("what", style="bold")
    table.add_column("value")
    version = v["release"] or "unknown (no AUTOPILOT_VERSION)"
    table.add_row("vehicle", f"{v['type']} (MAV_TYPE {_fmt(v['mav_type'])}), sysid {v['sysid']}")
    firmware = v.get("firmware") or v["autopilot"]
    table.add_row("autopilot", firmware if v["release"] else f"{firmware} {version}")
    table.add_row("mode", s["mode"])
    table.add_row("armed", _fmt(s["armed"]))
    table.add_row("in air", f"{_fmt(s['in_air'])} ({s['landed_state']})")
    table.add_row("position", _fmt_point(report["position"]))
    table.add_row("altitude above home", _fmt(report["alt_rel_m"], " m"))
    table.add_row("home", _fmt_point(report["home"]))
    table.add_row("distance to home", _fmt(report["distance_to_home_m"], " m"))
    b = report["battery"]
    table.add_row("battery", f"{_fmt(b['percent'], ' %')}, {_fmt(b['voltage_v'], ' V')}")
    g = report["gps"]
    table.add_row("GPS", f"{g['fix']}, {g['satellites']} satellites, HDOP {_fmt(g['hdop'])}")
    table.add_row("heartbeat age", _fmt(s["heartbeat_age_s"], " s"))
    table.add_row("MAVLink signing", signing_line(report.get("signing")))
    console.print(table)
    ptable = Table(title="RTL parameters")
    ptable.add_column("parameter", style="bold")
    ptable.add_column("value", justify="right")
    ptable.add_column("type")
    for name, p in report["rtl_params"].items():
        ptable.add_row(name, f"{p['value']:g}", p["type"])
    for name in report["rtl_params_missing"]:
        ptable.add_row(name, "—", "not on this autopilot")
    console.print(ptable)
    dest = report.get("destination")
    if dest is not None:
        rally = dest["rally_points"]
        items = dest["mission_items"]
        console.print(
            f"Return destinations: RTL_TYPE {dest['rtl_type']}; "
            f"rally points {'not read (unused)' if rally is None else rally}; "
            f"mission {'not read (unused)' if items is None else f'{items} items'}"
            + (", with a landing" if dest["mission_landing"] else "")
        )


def status_params(autopilot: str) -> tuple[str, ...]:
    """The Return parameters of this autopilot family, by its own names."""
    family = autopilot_for(autopilot)
    return STATUS_PARAMS if family is None else family.status_params()


async def _read_params(vehicle: Vehicle, names: tuple[str, ...] = STATUS_PARAMS
                       ) -> tuple[dict[str, dict[str, Any]], list[str]]:
    values, missing = await vehicle.read_params(names)
    params = {n: {"value": p.value, "type": p.type} for n, p in values.items()}
    return params, missing


async def _destination(
    vehicle: Vehicle, info: VehicleInfo, timeout_s: float
) -> dict[str, Any] | None:
    """RTL_TYPE, what it reads on the vehicle and whether PX4 can use it (issue 10 item 7)."""
    family = autopilot_for(info.autopilot)
    if family is None or family.destination_param is None:
        return None
    from rtlctl.core.destination import stored_hazard, unreadable_rally_points
    from rtlctl.core.planning import needs_mission, needs_rally_points
    from rtlctl.core.returnlogic import Rule, rule_for_version
    from rtlctl.flows.gather import facts_from_info, read_stored_places

    stored = await read_stored_places(vehicle, info.autopilot, timeout_s)
    rtl_type = stored.rtl_type
    if rtl_type is None:
        return None
    rule = rule_for_version(info.flight_sw_version or 0) or Rule.PX4_1_16
    quirks = facts_from_info(info).quirks
    mission = stored.mission
    return {
        "rtl_type": rtl_type,
        "rally_points": len(stored.rally_points) if needs_rally_points(rtl_type) else None,
        "unsafe_rally_points": [i + 1 for i in unreadable_rally_points(stored.rally_points,
                                                                       quirks)],
        "mission_items": (
            None if not needs_mission(rtl_type) else (0 if mission is None else len(mission.items))
        ),
        "mission_landing": None if mission is None else mission.has_landing,
        "hazard": stored_hazard(rule, rtl_type, stored.rally_points, mission, quirks),
        "notes": list(stored.notes) + ([] if quirks.knows_rtl_type(rtl_type)
                                       else [quirks.unknown_rtl_type(rtl_type)]),
    }


async def _report_of(vehicle: Vehicle, timeout_s: float) -> dict[str, Any]:
    """One vehicle's --json document (the fleet table renders a list of them)."""
    import asyncio

    telemetry = asyncio.create_task(vehicle.wait_for_telemetry(TELEMETRY_WAIT_S))
    info = await vehicle.info()
    params, missing = await _read_params(vehicle, status_params(info.autopilot))
    await telemetry
    custom_mode = vehicle.custom_mode()
    report = build_report(vehicle.url, info, vehicle.snapshot(), params, missing, custom_mode)
    report["destination"] = await _destination(vehicle, info, timeout_s)
    stats = getattr(vehicle, "link_stats", None)
    report["signing"] = stats.as_dict() if stats is not None else None
    return report


async def _status(url: str, timeout_s: float, selection: Selection | None = None) -> dict[str, Any]:
    from rtlctl.vehicle import connect

    async with connect(url, timeout_s, selection) as vehicle:
        return await _report_of(vehicle, timeout_s)


async def _fleet_status(url: str, timeout_s: float, selection: Selection) -> list[dict[str, Any]]:
    """Every selected vehicle's report, read concurrently (one settle window for all)."""
    import asyncio

    from rtlctl.vehicle import connect_fleet

    async with connect_fleet(url, timeout_s, selection) as fleet:
        return list(await asyncio.gather(*(_report_of(v, timeout_s) for v in fleet)))


def _cell(v: Any, fmt: str = "{}") -> str:
    return "—" if v is None else fmt.format(v)


def _return_alt_m(params: dict[str, dict[str, Any]]) -> float | None:
    """The return altitude in metres, by whichever name this autopilot has."""
    for name, scale in (("RTL_RETURN_ALT", 1.0), ("RTL_ALT_M", 1.0), ("RTL_ALT", 0.01)):
        if name in params:
            return round(float(params[name]["value"]) * scale, 2)
    return None


_SHORT_FIX = {0: "none", 1: "none", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTKf", 6: "RTK"}


def render_fleet_table(reports: list[dict[str, Any]], console: Console) -> None:
    """One row per vehicle, readable at 20 rows in 80 columns (no vertical rules)."""
    from rich import box
    from rich.table import Table

    url = reports[0]["connect"] if reports else ""
    table = Table(
        title=f"rtlctl status — {len(reports)} vehicles on {url}", title_justify="left",
        box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, padding=(0, 1),
        collapse_padding=True,
    )
    for col in ("id", "type", "release", "mode", "armed", "alt m", "home m", "bat %", "GPS",
                "hb s", "RTL m"):
        table.add_column(col, justify="left" if col in ("type", "release", "mode", "armed", "GPS")
                         else "right", no_wrap=True)
    for r in reports:
        v, s, g = r["vehicle"], r["state"], r["gps"]
        return_alt_m = _return_alt_m(r["rtl_params"])
        table.add_row(
            str(v["sysid"]), v["type"], v["release"] or "?", s["mode"],
            ("in air" if s["in_air"] else "yes") if s["armed"] else "no",
            _cell(r["alt_rel_m"], "{:.1f}"), _cell(r["distance_to_home_m"], "{:.0f}"),
            _cell(r["battery"]["percent"], "{:.0f}"),
            f"{_SHORT_FIX.get(g['fix_type'], str(g['fix_type']))}/{g['satellites']}",
            _cell(s["heartbeat_age_s"], "{:.1f}"), _cell(return_alt_m, "{:g}"),
        )
    console.print(table)


@app.command()
def status(
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    json_out: JsonOpt = False,
    sysid: SysidOpt = None,
    all_vehicles: AllOpt = False,
) -> None:
    """Show the vehicle: type, autopilot and version, mode, armed, position, home, battery, GPS,
    and the RTL parameters it will return with. Reads only; changes nothing on the vehicle.

    Example: rtlctl status --connect udpin://0.0.0.0:14550 --json

    With --all (or several --sysid): one row per vehicle (id, type, release, mode, armed or in
    the air, altitude, distance to home, battery, GPS fix/satellites, heartbeat age, return
    altitude); --json prints a list of the one-vehicle documents.

    Exit codes: 0 shown; 2 bad option or --connect URL, or several vehicles answered and
    no --sysid/--all chose (the ids are listed); 3 no vehicle heard within --timeout (or the
    port/device cannot be opened, or two sources claim one system id); 130 Ctrl-C.
    """

    async def body() -> int:
        from rich.console import Console

        selection = Selection.of(sysid, all_vehicles)
        if is_fleet(selection):
            reports = await _fleet_status(connect, timeout, selection)
            if json_out:
                typer.echo(json.dumps(reports, indent=2))
            else:
                render_fleet_table(reports, Console())
            return 0
        report = await _status(connect, timeout, selection)
        if json_out:
            typer.echo(json.dumps(report, indent=2))
        else:
            render_table(report, Console())
            hazard = (report.get("destination") or {}).get("hazard")
            if hazard:
                typer.echo(f"WARNING: {hazard}", err=True)
        return 0

    run_command(body)
