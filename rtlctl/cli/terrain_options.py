"""`--terrain FILE`, `--terrain-margin M`, `--accept-terrain`: one definition for every command."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any

import typer

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import MAX_DISTANCE_M, number_option
from rtlctl.core.groundwatch import DEFAULT_MARGIN_M

if TYPE_CHECKING:
    from rtlctl.base.dem import Dem
    from rtlctl.core.planning import PlanReport
    from rtlctl.core.terrain import TerrainReport

TerrainOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--terrain",
        metavar="FILE",
        help="Check the return path against this elevation model: a GeoTIFF in any CRS, an "
        "SRTM .hgt tile, or a directory of tiles; repeat for several files.",
    ),
]
TerrainMarginOpt = Annotated[
    float | None,
    typer.Option(
        "--terrain-margin",
        metavar="M",
        callback=number_option("--terrain-margin", 0.0, MAX_DISTANCE_M, "m"),
        help=f"With --terrain: the clearance over the ground the return must keep, metres "
        f"(default {DEFAULT_MARGIN_M:g}).",
    ),
]
AcceptTerrainOpt = Annotated[
    bool,
    typer.Option(
        "--accept-terrain",
        help="With --terrain: send Return even when the path clears the ground by less than "
        "the margin.",
    ),
]


def terrain_check(
    report: PlanReport, terrain: list[str] | None, margin_m: float | None
) -> TerrainReport | None:
    """The terrain check of `report`'s plan when --terrain was given (exit 2 on a bad DEM)."""
    if not terrain:
        _no_terrain(margin_m, False)
        return None
    from rtlctl.base.dem import open_dem
    from rtlctl.flows.terrain import terrain_for

    return terrain_for(report, open_dem(terrain), DEFAULT_MARGIN_M if margin_m is None
                       else margin_m)


def _no_terrain(margin_m: float | None, accept: bool) -> None:
    if margin_m is not None or accept:
        what = "--terrain-margin" if margin_m is not None else "--accept-terrain"
        raise UsageError(f"{what} needs --terrain FILE (the elevation model to check against)")


def request_fields(
    terrain: list[str] | None, margin_m: float | None, accept: bool = False
) -> dict[str, Any]:
    """ReturnRequest's terrain fields; the DEM opened (headers only) before anything connects,
    so a bad file is exit 2 with nothing sent."""
    if not terrain:
        _no_terrain(margin_m, accept)
        return {}
    from rtlctl.base.dem import open_dem

    return {"terrain": open_dem(terrain), "accept_terrain": accept,
            "terrain_margin_m": DEFAULT_MARGIN_M if margin_m is None else margin_m}


def check_dry_run_terrain(
    terrain: list[str] | None, margin_m: float | None, dry_run: bool, selection: object
) -> Dem | None:
    """`set-params --terrain`: only with --dry-run, one vehicle; the DEM opened before
    connecting (exit 2, nothing sent)."""
    if not terrain:
        _no_terrain(margin_m, False)
        return None
    if not dry_run:
        raise UsageError("--terrain checks what a dry run would write: add --dry-run")
    from rtlctl.base.selection import is_fleet

    if is_fleet(selection):  # type: ignore[arg-type]
        raise UsageError("--terrain checks one vehicle's return; drop --all/--sysid")
    from rtlctl.base.dem import open_dem

    return open_dem(terrain)


async def dry_run_terrain(
    dem: Dem | None, margin_m: float | None, plan_rows: object, url: str, timeout_s: float,
    selection: object,
) -> tuple[dict[str, Any] | None, list[str]]:
    """`set-params --dry-run --terrain`: the terrain check of the return with the values the dry
    run would write — its JSON object and its text lines ((None, []) without --terrain)."""
    if dem is None:
        return None, []
    from rtlctl.core.terrain import terrain_notes, terrain_to_dict
    from rtlctl.flows.terrain import terrain_with_values
    from rtlctl.ui.terrainview import clearance_text

    writes = {r.name: float(r.new) for r in getattr(plan_rows, "writes", ())}
    t = await terrain_with_values(url, timeout_s, selection, writes, dem,  # type: ignore[arg-type]
                                  DEFAULT_MARGIN_M if margin_m is None else margin_m)
    if t is None:
        note = ("terrain: the vehicle is on the ground, so there is no return to check; plan one "
                "with `rtlctl plan --from N,E,UP --home LAT,LON,ALT --terrain FILE --profile "
                "PROFILE`")
        return {"checked": False, "notes": [note]}, [note]
    lines = [f"terrain with these values: {clearance_text(t)}",
             *(f"warning: {n}" for n in terrain_notes(t))]
    return {"checked": True, **terrain_to_dict(t)}, lines
