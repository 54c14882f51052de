"""`--terrain FILE`: the planned return checked against an elevation model.

The glue between the file reader (base/dem: headers, then only the windows the path crosses)
and the pure check (core/terrain). `plan`, `return`, `watch`, `check` and `set-params` all call
`terrain_for`, so they can never disagree about the same return.
"""

from __future__ import annotations

from rtlctl.base.dem import Dem, open_dem
from rtlctl.base.errors import UsageError
from rtlctl.core.planning import PlanReport, profile_points
from rtlctl.core.terrain import TerrainReport, check_clearance, follows_terrain, sample_path


def terrain_for(report: PlanReport, dem: Dem | str, margin_m: float) -> TerrainReport:
    """The clearance of `report`'s plan over `dem` (a Dem, or the path to open)."""
    if isinstance(dem, str):
        dem = open_dem(dem)
    places = report.places
    if places is None:
        raise UsageError(
            "--terrain needs to know where home is: add --home LAT,LON,ALT_AMSL to the offline "
            "plan (or use a .plan with a planned home position)"
        )
    plan = report.plan
    dest = plan.destination.point if plan.destination is not None else places.home
    samples = sample_path(profile_points(plan), places.vehicle, dest, dem.resolution_m)
    sampler = dem.sampler_for([*samples.lats, places.home.lat_deg],
                              [*samples.lons, places.home.lon_deg])
    return check_clearance(
        samples, sampler, home=places.home, destination_amsl_m=dest.alt_amsl_m,
        return_alt_m=plan.return_alt_m, margin_m=margin_m, spacing_m=dem.resolution_m,
        follows_terrain=follows_terrain(report),
    )
