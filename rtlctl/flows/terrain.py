"""`--terrain FILE`: the planned return checked against an elevation model.

The glue between the file reader (base/dem: headers, then only the windows the path crosses)
and the pure check (core/terrain). `plan`, `return`, `watch`, `check` and `set-params` all call
`terrain_for`, so they can never disagree about the same return.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from rtlctl.base.errors import RefusedError
from rtlctl.core.planning import PlanReport
from rtlctl.core.terrain import (
    GroundWatch,
    TerrainReport,
    follows_terrain,
    in_terrain_frame,
    plan_clearance,
    plan_samples,
    query_points,
    refusal_text,
    suggested_setting,
    terrain_notes,
)
from rtlctl.ui.dashboard.context import Context

if TYPE_CHECKING:
    from rtlctl.base.dem import Dem
    from rtlctl.base.selection import Selection


def terrain_for(report: PlanReport, dem: Dem | str, margin_m: float) -> TerrainReport:
    """The clearance of `report`'s plan over `dem` (a Dem, or the path to open)."""
    if isinstance(dem, str):
        from rtlctl.base.dem import open_dem

        dem = open_dem(dem)
    report = terrain_frame(report, dem)
    samples = plan_samples(report, dem.resolution_m)
    sampler = dem.sampler_for(*query_points(report, samples))
    return plan_clearance(report, samples, sampler, margin_m, dem.resolution_m)


def terrain_frame(report: PlanReport, dem: Dem) -> PlanReport:
    """The plan as ArduCopter makes it with RTL_ALT_TYPE 1 (start altitude above the DEM)."""
    if not follows_terrain(report) or report.places is None:
        return report
    v = report.places.vehicle
    ground = dem.sampler_for([v.lat_deg], [v.lon_deg]).ground_m(v.lat_deg, v.lon_deg)
    return in_terrain_frame(report, ground)


WATCH_PAD_M = 60.0  # in flight the vehicle strays from the planned line: read this much beside it


@dataclass(frozen=True)
class TerrainCheck:
    """The check before Return is sent and the ground the watch measures against."""

    report: TerrainReport
    watch: GroundWatch


def check_for_flight(report: PlanReport, dem: Dem, margin_m: float) -> TerrainCheck:
    """`terrain_for`, plus a sampler wide enough to follow the vehicle along the path."""
    report = terrain_frame(report, dem)
    samples = plan_samples(report, dem.resolution_m)
    pad = min(256, math.ceil(WATCH_PAD_M / dem.resolution_m))
    wide = dem.sampler_for(*query_points(report, samples), pad_px=pad)
    result = plan_clearance(report, samples, wide, margin_m, dem.resolution_m)
    return TerrainCheck(result, GroundWatch(wide, margin_m))


def terrain_gate(
    report: PlanReport, dem: Dem, margin_m: float, accept: bool, note: Callable[[str], None]
) -> TerrainCheck:
    """`return --terrain`: refuse (exit 4, nothing sent) a path that clears the ground by less
    than the margin, unless --accept-terrain; say the clearance either way."""
    check = check_for_flight(report, dem, margin_m)
    t = check.report
    for text in terrain_notes(t):
        note(f"warning: {text}")
    if t.clears:
        note(f"terrain: the return clears the ground by {t.min_clearance_m:.1f} m "
             f"(margin {t.margin_m:g} m)")
    elif accept:
        note(f"warning: {refusal_text(t, suggested_setting(report, t))}; sending Return anyway "
             "(--accept-terrain)")
    else:
        raise RefusedError(f"Return not sent: {refusal_text(t, suggested_setting(report, t))}")
    return check


def with_ground(ctx: Context, check: TerrainCheck | None) -> Context:
    """The dashboard's context with the ground under the profile and the in-flight watch."""
    if check is None:
        return ctx
    ground = () if check.report.follows_terrain else check.report.profile
    return replace(ctx, ground=ground, terrain=check.watch)


async def terrain_with_values(
    url: str, timeout_s: float, selection: Selection | None, new_values: dict[str, float],
    dem: Dem, margin_m: float,
) -> TerrainReport | None:
    """`set-params --dry-run --terrain`: the return from where the vehicle is now, with the
    values the dry run would write; None when it is on the ground (no return to check)."""
    from rtlctl.core.planning import report_from_snapshot, rtl_type_of
    from rtlctl.flows.gather import facts_from_info, read_plan_params, read_stored_places
    from rtlctl.vehicle import connect

    async with connect(url, timeout_s, selection) as vehicle:
        info = await vehicle.info()
        await vehicle.wait_for_telemetry(timeout_s=min(timeout_s, 3.0))
        params = await read_plan_params(vehicle, info, timeout_s)
        values = {**params, **new_values}
        stored = await read_stored_places(vehicle, info.autopilot, timeout_s,
                                          rtl_type=rtl_type_of(values))
        snap = vehicle.snapshot()
    if snap.on_ground or not (snap.in_air or snap.armed):
        return None
    report = report_from_snapshot(snap, facts_from_info(info, snap), values,
                                  rally_points=stored.rally_points, mission=stored.mission)
    return terrain_for(report, dem, margin_m)
