"""Elevation models from files (GeoTIFF in any CRS, SRTM .hgt, several tiles): the one reader.

Opening only reads each file's header; `Dem.sampler_for` then reads the few small windows the
queried points cross — a 5 km return over a 1 m lidar DEM reads a strip a few hundred thousand
pixels large, not the 25 million of its bounding box. What it returns, `ElevationSampler`, holds
plain arrays and does no I/O: core/terrain.py and the sim query it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import rasterio
from affine import Affine
from rasterio.crs import CRS
from rasterio.enums import ColorInterp
from rasterio.errors import RasterioError
from rasterio.warp import transform as warp_transform
from rasterio.windows import Window

from rtlctl.base.errors import UsageError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

TILE_SUFFIXES = (".tif", ".tiff", ".hgt", ".vrt", ".img", ".dem", ".asc")
METRE_UNITS = frozenset({"", "m", "metre", "metres", "meter", "meters", "metre(s)"})
# Points per window: a window spans at most this many pixels each way (a diagonal path), so
# reading a path costs about CHUNK pixels per pixel of path length.
CHUNK = 64
METRES_PER_DEG = 111_320.0
WGS84 = CRS.from_epsg(4326)


@dataclass(frozen=True)
class Grid:
    """One block of heights in one file's pixel grid (`row0`, `col0`: its top-left pixel)."""

    row0: int
    col0: int
    heights: npt.NDArray[np.float32]  # NaN where the file has no data


@dataclass(frozen=True)
class Tile:
    """One file's header: what is needed to find a point's pixel in it."""

    path: str
    crs: CRS
    transform: Affine
    width: int
    height: int
    nodata: float | None
    resolution_m: float
    lonlat: bool  # the file is in WGS84 longitude/latitude: no transformation needed
    inverse: Affine  # map coordinates → (col, row)

    def pixels(self, lats: FloatArray, lons: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(row, col) of each point, fractional; outside the file when < 0 or >= its size."""
        if self.lonlat:
            xs, ys = lons, lats
        else:
            tx, ty = warp_transform(WGS84, self.crs, lons.tolist(), lats.tolist())
            xs, ys = np.asarray(tx, dtype=np.float64), np.asarray(ty, dtype=np.float64)
        inv = self.inverse
        cols = inv.a * xs + inv.b * ys + inv.c
        rows = inv.d * xs + inv.e * ys + inv.f
        return np.asarray(rows, dtype=np.float64), np.asarray(cols, dtype=np.float64)

    def pixel(self, lat: float, lon: float) -> tuple[int, int]:
        """The (row, col) of the pixel holding one point."""
        if self.lonlat:
            x, y = lon, lat
        else:
            tx, ty = warp_transform(WGS84, self.crs, [lon], [lat])
            x, y = tx[0], ty[0]
        inv = self.inverse
        return (math.floor(inv.d * x + inv.e * y + inv.f),
                math.floor(inv.a * x + inv.b * y + inv.c))

    def inside(self, rows: FloatArray, cols: FloatArray) -> BoolArray:
        ok = (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)
        return np.asarray(ok, dtype=np.bool_)


@dataclass(frozen=True)
class ElevationSampler:
    """Ground heights (metres AMSL) from the blocks read: pure, no file is touched again."""

    tiles: tuple[Tile, ...]
    grids: tuple[tuple[Grid, ...], ...]  # per tile
    resolution_m: float

    def heights_m(self, lats: Sequence[float] | FloatArray,
                  lons: Sequence[float] | FloatArray) -> tuple[FloatArray, BoolArray]:
        """Each point's ground (NaN: a hole in the data) and whether it lies outside every
        file's cover. The first file with data at a point answers (tiles may overlap)."""
        la = np.asarray(lats, dtype=np.float64)
        lo = np.asarray(lons, dtype=np.float64)
        ground = np.full(la.shape, np.nan)
        covered = np.zeros(la.shape, dtype=np.bool_)
        for tile, grids in zip(self.tiles, self.grids, strict=True):
            rows, cols = tile.pixels(la, lo)
            inside = tile.inside(rows, cols)
            covered |= inside
            r = np.floor(np.where(inside, rows, -1)).astype(np.int64)
            c = np.floor(np.where(inside, cols, -1)).astype(np.int64)
            for g in grids:
                h, w = g.heights.shape
                take = (np.isnan(ground) & inside & (r >= g.row0) & (r < g.row0 + h)
                        & (c >= g.col0) & (c < g.col0 + w))
                if take.any():
                    ground[take] = g.heights[r[take] - g.row0, c[take] - g.col0]
        return ground, ~covered

    def ground_m(self, lat: float, lon: float) -> float | None:
        """One point's ground; None outside the cover or over a hole. Plain Python for one
        point: the sim asks every physics step."""
        for tile, grids in zip(self.tiles, self.grids, strict=True):
            row, col = tile.pixel(lat, lon)
            if not (0 <= row < tile.height and 0 <= col < tile.width):
                continue
            for g in grids:
                h, w = g.heights.shape
                r, c = row - g.row0, col - g.col0
                if 0 <= r < h and 0 <= c < w:
                    value = float(g.heights[r, c])
                    if not math.isnan(value):
                        return value
        return None


@dataclass(frozen=True)
class Dem:
    """The files of one elevation model, opened (headers only)."""

    source: str  # as the user named it
    tiles: tuple[Tile, ...]

    @property
    def resolution_m(self) -> float:
        """The finest pixel of the files, in metres: the spacing paths are sampled at."""
        return min(t.resolution_m for t in self.tiles)

    def sampler_for(self, lats: Sequence[float] | FloatArray,
                    lons: Sequence[float] | FloatArray, pad_px: int = 0) -> ElevationSampler:
        """A sampler holding just the windows that cover these points (in path order), and
        `pad_px` pixels around them."""
        la = np.asarray(lats, dtype=np.float64)
        lo = np.asarray(lons, dtype=np.float64)
        grids = []
        for tile in self.tiles:
            rows, cols = tile.pixels(la, lo)
            inside = tile.inside(rows, cols)
            grids.append(tuple(_read_chunks(tile, rows[inside], cols[inside], pad_px)))
        return ElevationSampler(self.tiles, tuple(grids), self.resolution_m)

    def whole(self) -> ElevationSampler:
        """Every file read whole (the sim, which may fly anywhere over a small DEM)."""
        grids = tuple((_read(t, Window(0, 0, t.width, t.height)),) for t in self.tiles)
        return ElevationSampler(self.tiles, grids, self.resolution_m)


def _read_chunks(tile: Tile, rows: FloatArray, cols: FloatArray, pad: int = 0) -> Iterable[Grid]:
    if rows.size == 0:
        return []
    r = np.floor(rows).astype(np.int64)
    c = np.floor(cols).astype(np.int64)
    out = []
    with rasterio.open(tile.path) as ds:
        for i in range(0, r.size, CHUNK):
            rr, cc = r[i:i + CHUNK], c[i:i + CHUNK]
            r0, c0 = max(0, int(rr.min()) - pad), max(0, int(cc.min()) - pad)
            r1 = min(tile.height, int(rr.max()) + pad + 1)
            c1 = min(tile.width, int(cc.max()) + pad + 1)
            win = Window(c0, r0, c1 - c0, r1 - r0)
            out.append(_read(tile, win, ds))
    return out


def _read(tile: Tile, win: Window, ds: rasterio.DatasetReader | None = None) -> Grid:
    if ds is None:
        with rasterio.open(tile.path) as opened:
            return _read(tile, win, opened)
    heights = ds.read(1, window=win).astype(np.float32)
    if tile.nodata is not None:
        heights[heights == np.float32(tile.nodata)] = np.nan
    return Grid(int(win.row_off), int(win.col_off), heights)


def open_dem(source: str | Sequence[str], option: str = "--terrain") -> Dem:
    """Open FILE, several files, or a directory of tiles; UsageError (exit 2) naming the file
    and the fix when one is missing, is no elevation model, or is not in metres."""
    names = [source] if isinstance(source, str) else list(source)
    paths: list[Path] = []
    for name in names:
        paths += _files_of(Path(name), option)
    tiles = tuple(_open_tile(p, option) for p in paths)
    return Dem(", ".join(names), tiles)


def _files_of(path: Path, option: str) -> list[Path]:
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in TILE_SUFFIXES)
        if not files:
            raise UsageError(
                f"{option} {path}: the directory holds no elevation tiles "
                f"({', '.join(TILE_SUFFIXES)}); point it at the DEM's files"
            )
        return files
    if not path.exists():
        raise UsageError(f"{option} {path}: no such file; give a GeoTIFF or SRTM .hgt DEM")
    return [path]


def _open_tile(path: Path, option: str) -> Tile:
    try:
        with rasterio.open(path) as ds:
            return _tile_of(ds, path, option)
    except RasterioError as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UsageError(
            f"{option} {path}: not an elevation model rasterio can read ({reason}); give a "
            "GeoTIFF or SRTM .hgt DEM"
        ) from None


def _tile_of(ds: rasterio.DatasetReader, path: Path, option: str) -> Tile:
    if ds.count != 1 or ds.colorinterp[0] in (ColorInterp.palette, ColorInterp.red):
        raise UsageError(
            f"{option} {path}: not an elevation model ({ds.count} band(s), an image?); a DEM "
            "has one band of heights"
        )
    if ds.crs is None:
        raise UsageError(
            f"{option} {path}: the file has no coordinate reference system; give a "
            "georeferenced DEM (GeoTIFF with its CRS, or SRTM .hgt)"
        )
    unit = (ds.units[0] or "").strip().lower() if ds.units else ""
    if unit not in METRE_UNITS:
        raise UsageError(
            f"{option} {path}: heights are in {ds.units[0]!r}, not metres; convert the DEM to "
            "metres (e.g. gdal_calc.py -A IN --calc='A*0.3048' --outfile OUT)"
        )
    vertical = _vertical_unit(ds.crs)
    if vertical is not None:
        raise UsageError(
            f"{option} {path}: its vertical CRS measures heights in {vertical}, not metres; "
            "convert the DEM to metres"
        )
    return Tile(str(path), ds.crs, ds.transform, ds.width, ds.height,
                None if ds.nodata is None else float(ds.nodata),
                _resolution_m(ds), _is_lonlat(ds.crs), ~ds.transform)


def _vertical_unit(crs: CRS) -> str | None:
    """A compound CRS's vertical unit when it is not the metre (NAVD88 in US feet...)."""
    wkt = crs.to_wkt()
    at = max(wkt.find("VERT_CS"), wkt.find("VERTCRS"))
    if at < 0:
        return None
    vertical = wkt[at:].lower()
    for unit in ("us survey foot", "foot", "feet"):
        if unit in vertical:
            return unit
    return None


def _is_lonlat(crs: CRS) -> bool:
    return bool(crs.is_geographic and crs.to_epsg() == 4326)


def _resolution_m(ds: rasterio.DatasetReader) -> float:
    res_x, res_y = abs(ds.res[0]), abs(ds.res[1])
    if not ds.crs.is_geographic:
        factor = ds.crs.linear_units_factor[1] if ds.crs.linear_units else 1.0
        return float(min(res_x, res_y) * factor)
    lat = (ds.bounds.top + ds.bounds.bottom) / 2
    return float(min(res_y * METRES_PER_DEG, res_x * METRES_PER_DEG * math.cos(math.radians(lat))))
