"""Terrain under the return: the DEM reader (base/dem) and the clearance check (core/terrain)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rtlctl.base.dem import open_dem
from rtlctl.base.errors import UsageError
from rtlctl.base.snapshot import GeoPoint
from rtlctl.core.planning import Places, PlanReport, VehicleFacts, build_report, start_from_offset
from rtlctl.core.returnlogic import Airframe, Rule, offset_deg, version_for_release
from rtlctl.core.terrain import NOISE_M, BoolArray, FloatArray, check_clearance, sample_path
from rtlctl.flows.terrain import terrain_for
from tests import dem_files
from tests.dem_files import HOME

pytestmark = pytest.mark.timeout(120)

HOME_POINT = GeoPoint(*HOME)


def report_from(north_m: float, up_m: float, return_alt_m: float = 60.0,
                rule: Rule = Rule.PX4_1_16, profile: dict[str, float] | None = None,
                airframe: Airframe = Airframe.MC) -> PlanReport:
    lat, lon = offset_deg(HOME[0], HOME[1], north_m, 0.0)
    places = Places(HOME_POINT, GeoPoint(lat, lon, HOME[2] + up_m))
    facts = None if rule.is_px4 else VehicleFacts("ArduPilot", version_for_release(4, 6, 3))
    return build_report(
        start=start_from_offset(north_m, 0.0, up_m), facts=facts, airframe=airframe,
        in_fixed_wing=False, vehicle_params=None,
        profile_params={"RTL_RETURN_ALT": return_alt_m, **(profile or {})},
        rule_override=rule, places=places,
    )


class FlatSampler:
    """Pure stand-in for base/dem: ground = f(north of home)."""

    def __init__(self, ground_of_north: Callable[[FloatArray], FloatArray]) -> None:
        self.f = ground_of_north

    def heights_m(self, lats: Sequence[float] | FloatArray,
                  lons: Sequence[float] | FloatArray) -> tuple[FloatArray, BoolArray]:
        la = np.asarray(lats, dtype=np.float64)
        north = np.radians(la - HOME[0]) * 6_371_000.0
        return self.f(north), np.zeros(la.shape, dtype=np.bool_)


def test_sample_path_spacing_and_ends() -> None:
    lat, lon = offset_deg(HOME[0], HOME[1], 1000.0, 0.0)
    s = sample_path([(1000.0, 20.0), (1000.0, 60.0), (0.0, 60.0), (0.0, 30.0)],
                    GeoPoint(lat, lon, 0), HOME_POINT, 2.0)
    assert s.lats.size == 501
    assert math.isclose(s.lats[0], lat, abs_tol=1e-9) and math.isclose(s.lats[-1], HOME[0])
    assert np.all(s.alt_m == 60.0)  # only the cruise is sampled: climb and descent are vertical


@settings(deadline=None, max_examples=40)
# Found by hypothesis in CI: a need of top + margin = 3.0 came back as 3.0000000000000027 (the
# DEM height minus home's altitude) and was suggested as 4 m.
@example(ridge_north=50.0, top=16.19, ret=20.0, margin=1.81)
@example(ridge_north=50.0, top=1.81, ret=20.0, margin=1.19)
@given(ridge_north=st.floats(50, 950), top=st.floats(0, 200).map(lambda x: round(x, 2)),
       ret=st.floats(20, 200), margin=st.floats(0, 40).map(lambda x: round(x, 2)))
def test_suggestion_clears_and_nothing_lower_does(ridge_north: float, top: float, ret: float,
                                                  margin: float) -> None:
    """The suggested altitude clears terrain + margin, one metre less would not (property)."""
    report = report_from(1000.0, 20.0, ret)
    sampler = FlatSampler(lambda n: HOME[2] + np.where(np.abs(n - ridge_north) < 10, top, 0.0))
    assert report.places is not None
    s = sample_path(
        [(1000.0, 20.0), (1000.0, report.plan.return_alt_m), (0.0, report.plan.return_alt_m)],
        report.places.vehicle, HOME_POINT, 1.0)
    t = check_clearance(s, sampler, home=HOME_POINT, destination_amsl_m=HOME[2],
                        return_alt_m=report.plan.return_alt_m, margin_m=margin, spacing_m=1.0)
    assert math.isclose(t.min_clearance_m, report.plan.return_alt_m - top, abs_tol=1e-6)
    assert t.clears == (report.plan.return_alt_m - top >= margin)
    assert t.suggested_return_alt_m - top >= margin - NOISE_M
    assert t.suggested_return_alt_m - 1 - top < margin - NOISE_M
    if top > 1:
        assert abs(t.from_home_m - ridge_north) <= 12


def test_ridge_geotiff(tmp_path: Path) -> None:
    dem = open_dem(str(dem_files.geotiff(tmp_path / "ridge.tif", dem_files.ridge(600, 538))))
    t = terrain_for(report_from(1000, 20, 60), dem, 15.0)
    assert math.isclose(t.min_clearance_m, 10.0, abs_tol=0.01)  # 60 m over a 50 m ridge
    assert not t.clears and t.suggested_return_alt_m == 65
    assert 560 <= t.from_home_m <= 640 and math.isclose(t.from_vehicle_m, 1000 - t.at_distance_m)
    assert t.home_ground_amsl_m == pytest.approx(488) and t.home_mismatch_m is None
    assert t.spacing_m == pytest.approx(5.0, rel=0.01)
    assert terrain_for(report_from(1000, 20, 65), dem, 15.0).clears


def test_slope_and_utm(tmp_path: Path) -> None:
    """A UTM-projected DEM (metres, EPSG:32632) gives the same clearance as the geographic one."""
    geo = open_dem(str(dem_files.geotiff(tmp_path / "s.tif", dem_files.slope(0.05))))
    utm = open_dem(str(dem_files.utm_geotiff(tmp_path / "u.tif", dem_files.slope(0.05))))
    a = terrain_for(report_from(1000, 20, 60), geo, 15.0)
    b = terrain_for(report_from(1000, 20, 60), utm, 15.0)
    assert a.min_clearance_m == pytest.approx(10.0, abs=0.5)  # 50 m of slope at 1 km
    assert b.min_clearance_m == pytest.approx(a.min_clearance_m, abs=0.5)
    assert utm.resolution_m == pytest.approx(2.0)
    assert b.at_distance_m == pytest.approx(1000, abs=3)


def test_tile_edge_across_two_files(tmp_path: Path) -> None:
    """A ridge lying across the edge of two tiles is found whole, from either file."""
    heights = dem_files.ridge(600, 558)
    dem_files.split_north(tmp_path / "a.tif", tmp_path / "b.tif", heights, 600)
    both = open_dem(str(tmp_path))  # a directory of tiles
    assert len(both.tiles) == 2
    t = terrain_for(report_from(1000, 20, 60), both, 15.0)
    assert t.min_clearance_m == pytest.approx(-10.0, abs=0.01) and t.suggested_return_alt_m == 85
    listed = open_dem([str(tmp_path / "a.tif"), str(tmp_path / "b.tif")])
    assert terrain_for(report_from(1000, 20, 60), listed, 15.0) == t


def test_nodata_hole_is_named_not_checked(tmp_path: Path) -> None:
    path = dem_files.geotiff(tmp_path / "h.tif", dem_files.ridge(600, 538), hole=(550, 650))
    t = terrain_for(report_from(1000, 20, 60), open_dem(str(path)), 15.0)
    assert t.clears and t.unchecked_m == pytest.approx(100, abs=10)
    from rtlctl.core.terrain import terrain_notes

    assert any("no data under" in n for n in terrain_notes(t))


def test_hgt_tile(tmp_path: Path) -> None:
    path = dem_files.hgt(tmp_path, dem_files.ridge(600, 538, width_m=200))
    dem = open_dem(str(path))
    assert 60 < dem.resolution_m < 95  # 3 arc-seconds
    t = terrain_for(report_from(1000, 20, 60), dem, 15.0)
    assert t.min_clearance_m == pytest.approx(10.0, abs=1.0)


def test_home_off_the_dem_ground_is_named(tmp_path: Path) -> None:
    path = dem_files.geotiff(tmp_path / "f.tif", lambda n, e: 0 * n + 460.0)
    t = terrain_for(report_from(500, 20, 60), open_dem(str(path)), 15.0)
    assert t.home_mismatch_m == pytest.approx(28.0)
    from rtlctl.core.terrain import terrain_notes

    assert "28.0 m above the DEM's ground" in terrain_notes(t)[0]


def test_arducopter_terrain_following(tmp_path: Path) -> None:
    """RTL_ALT_TYPE 1: the altitude is above the ground, a ridge lower than the margin clears."""
    dem = open_dem(str(dem_files.geotiff(tmp_path / "r.tif", dem_files.ridge(600, 588))))
    following = report_from(1000, 20, rule=Rule.ARDUCOPTER_4_6,
                            profile={"RTL_ALT": 3000, "RTL_ALT_TYPE": 1})
    t = terrain_for(following, dem, 15.0)
    assert t.follows_terrain and t.clears and t.min_clearance_m == pytest.approx(30.0, abs=0.5)
    flat = report_from(1000, 20, rule=Rule.ARDUCOPTER_4_6, profile={"RTL_ALT": 3000})
    assert not terrain_for(flat, dem, 15.0).clears  # RTL_ALT_TYPE 0: the PX4 check


@pytest.mark.parametrize("case", ["text", "rgb", "feet", "vertical_feet", "missing", "empty_dir",
                                  "outside"])
def test_bad_dem_is_a_usage_error(case: str, tmp_path: Path) -> None:
    path = tmp_path / "x.tif"
    if case == "text":
        path.write_text("not a raster\n")
    elif case == "rgb":
        import rasterio

        with rasterio.open(path, "w", driver="GTiff", width=4, height=4, count=3,
                           dtype="uint8", crs="EPSG:4326",
                           transform=rasterio.transform.from_origin(8, 48, 0.1, 0.1)) as dst:
            dst.write(np.zeros((3, 4, 4), dtype="uint8"))
    elif case == "feet":
        dem_files.geotiff(path, dem_files.slope(0.0), units="ft")
    elif case == "vertical_feet":  # NAVD88 (ftUS) as the vertical CRS
        import rasterio

        with rasterio.open(path, "w", driver="GTiff", width=4, height=4, count=1,
                           dtype="float32", crs=rasterio.crs.CRS.from_string("EPSG:4326+6360"),
                           transform=rasterio.transform.from_origin(8, 48, 0.1, 0.1)) as dst:
            dst.write(np.zeros((1, 4, 4), dtype="float32"))
    elif case == "empty_dir":
        path = tmp_path / "tiles"
        path.mkdir()
    elif case == "outside":
        dem_files.geotiff(path, dem_files.slope(0.0), north_m=500)
    words = {"text": "not an elevation model", "rgb": "band", "feet": "not metres",
             "vertical_feet": "foot.*not metres",
             "missing": "no such file", "empty_dir": "no elevation tiles",
             "outside": "leaves the elevation model's cover"}[case]
    with pytest.raises(UsageError, match=words):
        terrain_for(report_from(1000, 20, 60), open_dem(str(path)), 15.0)


class RidgeGround:
    """PointSampler: home's altitude, 30 m higher between 40 and 60 m north of home."""

    def ground_m(self, lat: float, lon: float) -> float | None:
        north = math.radians(lat - HOME[0]) * 6_371_000.0
        return HOME[2] + (30.0 if 40 <= north <= 60 else 0.0)


def test_monitor_warns_while_clearance_is_below_margin() -> None:
    """The in-flight warning: on while over the ridge (30 m return, 0 m over it), off after."""
    from rtlctl.core.groundwatch import GroundWatch
    from rtlctl.core.monitor import Monitor, MonitorConfig, Warn
    from rtlctl.core.returnlogic import ReturnParams, plan_return
    from tests.replay_support import synthetic_mc_return

    plan = plan_return(distance_m=100, altitude_m=10, rule=Rule.PX4_1_16, params=ReturnParams.
                       from_px4({"RTL_RETURN_ALT": 30, "RTL_LAND_DELAY": 0, "NAV_ACC_RAD": 2},
                                base=ReturnParams.px4_defaults(Rule.PX4_1_16)))
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME_POINT,
                                    terrain=GroundWatch(RidgeGround(), 15.0)), 0.0)
    flags = []
    for s in synthetic_mc_return(plan, north0=100, up0=10):
        state = monitor.update(s)
        flags.append(any(kind is Warn.TERRAIN for kind, _ in state.warnings))
        if state.outcome is not None:
            break
    assert any(flags) and not flags[-1]
    first = flags.index(True)
    assert not any(flags[:first]) and not all(flags[first:])


def test_profile_chart_draws_the_ground() -> None:
    from rtlctl.ui.dashboard.chart import GROUND, profile_chart

    report = report_from(1000, 20, 60)
    ground = ((600.0, 50.0), (610.0, 50.0), (0.0, 0.0), (1000.0, 0.0))
    lines = profile_chart(report.plan, (), width=60, rows=8, ground=ground)
    assert GROUND in "".join(lines)
    column = [line[7 + round(600 * 59 / (1000 * 1.05))] for line in lines[:-1]]
    assert column.count(GROUND) >= 5  # a 50 m ridge under a 60 m path fills most of the rows
    assert GROUND not in "".join(profile_chart(report.plan, (), width=60, rows=8))


def test_plane_circle_over_home_is_checked(tmp_path: Path) -> None:
    """A plane cruising high over flat ground still circles home at RTL_DESCEND_ALT: a hill
    under the circle fails the check and names the descent altitude that clears it."""
    def hill_ring(north: FloatArray, east: FloatArray) -> FloatArray:
        r = np.hypot(north, east)
        return HOME[2] + np.where((r > 60) & (r < 100), 40.0, 0.0)

    dem = open_dem(str(dem_files.geotiff(tmp_path / "ring.tif", hill_ring)))
    plane = report_from(1000, 100, 100, airframe=Airframe.FW,
                        profile={"RTL_DESCEND_ALT": 30, "RTL_LAND_DELAY": -1})
    t = terrain_for(plane, dem, 15.0)
    assert t.min_clearance_m >= 15 and t.loiter_clearance_m == pytest.approx(-10, abs=0.01)
    assert not t.clears and t.suggested_descend_alt_m == 55
    from rtlctl.core.terrain import shortfall_text

    assert "RTL_DESCEND_ALT 55" in shortfall_text(t, "RTL_RETURN_ALT 100")
    from rtlctl.ui.terrainview import terrain_lines

    assert any("Circle:" in line for line in terrain_lines(t, plane))
    assert terrain_for(report_from(1000, 20, 60), dem, 15.0).loiter_clearance_m is None
