"""Elevation models for the terrain tests, built with rasterio in a tmp dir.

Every DEM is flat at HOME_ALT (home's own altitude) except what the builder adds: a ridge
running east-west `ridge_north_m` north of home, a slope, a hole. Returns start north of home
(`--from N,0,UP`), so a ridge between them is crossed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin
from rasterio.warp import transform as warp_transform

HOME = (47.397742, 8.545594, 488.0)
HOME_TEXT = "47.397742,8.545594,488"
M_PER_DEG = 111_320.0
NODATA = -9999.0

Heights = Callable[[npt.NDArray[np.float64], npt.NDArray[np.float64]], npt.NDArray[np.float64]]


def ridge(north_m: float, top_amsl_m: float, width_m: float = 60.0) -> Heights:
    """Flat at home's altitude, a ridge `width_m` wide centred `north_m` north of home."""
    def heights(north: npt.NDArray[np.float64], east: npt.NDArray[np.float64]) -> npt.NDArray[
            np.float64]:
        on = np.abs(north - north_m) <= width_m / 2
        return np.where(on, top_amsl_m, HOME[2]) + 0 * east
    return heights


def tent(north_m: float, rise_m: float, per_m: float) -> Heights:
    """A ridge `north_m` north of home, `rise_m` above home, its flanks `per_m` steep: gentle
    enough for a terrain-following copter to climb over."""
    def heights(north: npt.NDArray[np.float64], east: npt.NDArray[np.float64]) -> npt.NDArray[
            np.float64]:
        return HOME[2] + np.maximum(0.0, rise_m - per_m * np.abs(north - north_m)) + 0 * east
    return heights


def slope(per_m: float) -> Heights:
    """Rising `per_m` metres per metre northwards from home's altitude at home."""
    def heights(north: npt.NDArray[np.float64], east: npt.NDArray[np.float64]) -> npt.NDArray[
            np.float64]:
        return HOME[2] + per_m * north + 0 * east
    return heights


def geotiff(
    path: Path, heights: Heights, *, south_m: float = -500, north_m: float = 2500,
    half_width_m: float = 600, res_m: float = 5.0, units: str | None = None,
    hole: tuple[float, float] | None = None, dtype: str = "float32",
) -> Path:
    """A WGS84 GeoTIFF around home (`hole`: north_m from, to: nodata across the whole width)."""
    lat0, lon0, _ = HOME
    dlat = res_m / M_PER_DEG
    dlon = res_m / (M_PER_DEG * math.cos(math.radians(lat0)))
    rows = round((north_m - south_m) / res_m)
    cols = round(2 * half_width_m / res_m)
    top = lat0 + north_m / M_PER_DEG
    west = lon0 - half_width_m / (M_PER_DEG * math.cos(math.radians(lat0)))
    north = north_m - (np.arange(rows) + 0.5) * res_m
    east = -half_width_m + (np.arange(cols) + 0.5) * res_m
    nn, ee = np.meshgrid(north, east, indexing="ij")
    data = heights(nn, ee)
    if hole is not None:
        data = np.where((nn >= hole[0]) & (nn <= hole[1]), NODATA, data)
    _write(path, data.astype(dtype), CRS.from_epsg(4326), from_origin(west, top, dlon, dlat),
           units)
    return path


def utm_geotiff(path: Path, heights: Heights, res_m: float = 2.0, extent_m: float = 2500) -> Path:
    """The same kind of DEM in UTM zone 32N (EPSG:32632): metres, not degrees."""
    crs = CRS.from_epsg(32632)
    xs, ys = warp_transform(CRS.from_epsg(4326), crs, [HOME[1]], [HOME[0]])
    x0, y0 = xs[0], ys[0]
    n = round(2 * extent_m / res_m)
    north = extent_m - (np.arange(n) + 0.5) * res_m
    east = -extent_m + (np.arange(n) + 0.5) * res_m
    nn, ee = np.meshgrid(north, east, indexing="ij")
    _write(path, heights(nn, ee).astype("float32"), crs,
           from_origin(x0 - extent_m, y0 + extent_m, res_m, res_m), None)
    return path


def split_north(path_a: Path, path_b: Path, heights: Heights, edge_north_m: float) -> None:
    """Two tiles meeting `edge_north_m` north of home (the ridge may lie across the edge)."""
    geotiff(path_a, heights, south_m=-500, north_m=edge_north_m)
    geotiff(path_b, heights, south_m=edge_north_m, north_m=2500)


def hgt(directory: Path, heights: Heights) -> Path:
    """An SRTM 3-arc-second tile N47E008.hgt (1201 × 1201 big-endian int16) holding home."""
    n = 1201
    lats = 48.0 - np.arange(n) / (n - 1)
    lons = 8.0 + np.arange(n) / (n - 1)
    la, lo = np.meshgrid(lats, lons, indexing="ij")
    north = (la - HOME[0]) * M_PER_DEG
    east = (lo - HOME[1]) * M_PER_DEG * math.cos(math.radians(HOME[0]))
    path = directory / "N47E008.hgt"
    path.write_bytes(np.round(heights(north, east)).astype(">i2").tobytes())
    return path


def _write(path: Path, data: npt.NDArray[np.float32], crs: CRS, transform: object,
           units: str | None) -> None:
    with rasterio.open(
        path, "w", driver="GTiff", height=data.shape[0], width=data.shape[1], count=1,
        dtype=data.dtype, crs=crs, transform=transform, nodata=NODATA, tiled=True,
        blockxsize=256, blockysize=256,
    ) as dst:
        dst.write(data, 1)
        if units is not None:
            dst.units = (units,)
