"""`plan --terrain`: how long a 5 km return over a 1 m lidar DEM takes to check.

The DEM is a 1 m, tiled, deflate-compressed GeoTIFF in UTM 32N (EPSG:32632) as national lidar
DEMs come, 3.8 km × 3.8 km (14 million pixels) of rolling ground; the return runs 5 km along
its diagonal, from the north-east corner to home at the south-west. Timed, best of --runs:

- check: what `plan --terrain` adds to a plan — open the file (headers), sample the path every
  metre, read the windows the path crosses, compute the clearance (rtlctl.flows.terrain).
- whole-window baseline: reading the path's bounding box in one read (what a reader that does
  not window would do), measured in the same run on the same file: the ratio is the figure
  that holds on any machine; the goal is a check under 0.5 s.

Usage: python bench/terrain.py [--runs N] [--keep DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin
from rasterio.warp import transform as warp_transform
from rasterio.windows import Window

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rtlctl.base.dem import open_dem
from rtlctl.base.snapshot import GeoPoint
from rtlctl.core.planning import Places, build_report, start_from_offset
from rtlctl.core.returnlogic import Airframe, Rule, offset_deg
from rtlctl.flows.terrain import terrain_for

HOME = (47.397742, 8.545594, 488.0)
SIDE_M = 3800
RETURN_M = 5000.0


def write_lidar_dem(path: Path) -> None:
    crs = CRS.from_epsg(32632)
    xs, ys = warp_transform(CRS.from_epsg(4326), crs, [HOME[1]], [HOME[0]])
    x0, y0 = xs[0] - 100, ys[0] - 100  # home 100 m inside the south-west corner
    profile = dict(driver="GTiff", width=SIDE_M, height=SIDE_M, count=1, dtype="float32",
                   crs=crs, transform=from_origin(x0, y0 + SIDE_M, 1.0, 1.0), nodata=-9999.0,
                   tiled=True, blockxsize=256, blockysize=256, compress="deflate")
    rng = np.random.default_rng(1)
    with rasterio.open(path, "w", **profile) as dst:
        for row0 in range(0, SIDE_M, 512):
            rows = min(512, SIDE_M - row0)
            r = np.arange(row0, row0 + rows)[:, None]
            c = np.arange(SIDE_M)[None, :]
            ground = (HOME[2] + 25 * np.sin(c / 300.0) * np.cos(r / 410.0)
                      + rng.normal(0, 0.3, (rows, SIDE_M)))
            dst.write(ground.astype("float32"), 1, window=Window(0, row0, SIDE_M, rows))


def report_for_5km() -> object:
    north = east = RETURN_M / math.sqrt(2)
    lat, lon = offset_deg(HOME[0], HOME[1], north, east)
    places = Places(GeoPoint(*HOME), GeoPoint(lat, lon, HOME[2] + 40))
    return build_report(start=start_from_offset(north, east, 40), facts=None,
                        airframe=Airframe.MC, in_fixed_wing=False, vehicle_params=None,
                        profile_params={"RTL_RETURN_ALT": 80}, rule_override=Rule.PX4_1_16,
                        places=places)


def time_best(fn: object, runs: int) -> float:
    best = math.inf
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--keep", type=Path, default=None, help="keep the DEM in this directory")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        path = folder / "lidar-1m.tif"
        if not path.exists():
            write_lidar_dem(path)
        report = report_for_5km()
        result = terrain_for(report, open_dem(str(path)), 15.0)  # type: ignore[arg-type]

        def check() -> None:
            terrain_for(report, open_dem(str(path)), 15.0)  # type: ignore[arg-type]

        def whole_window() -> None:
            with rasterio.open(path) as ds:
                ds.read(1, window=Window(0, 0, SIDE_M - 100, SIDE_M - 100))

        check_s = time_best(check, args.runs)
        whole_s = time_best(whole_window, args.runs)
    print(f"DEM: 1 m lidar, {SIDE_M} × {SIDE_M} px, UTM 32N, deflate, 256 px tiles")
    print(f"return: {RETURN_M / 1000:g} km diagonal, {result.samples} samples every "
          f"{result.spacing_m:.2f} m; min clearance {result.min_clearance_m:.1f} m")
    print(f"check (open + sample + windows + clearance): {check_s * 1000:.0f} ms "
          f"(goal < 500 ms)")
    print(f"baseline, reading the path's bounding box whole: {whole_s * 1000:.0f} ms")
    print(f"ratio check / baseline: {check_s / whole_s:.2f}")
    return 0 if check_s < 0.5 else 1


if __name__ == "__main__":
    raise SystemExit(main())
