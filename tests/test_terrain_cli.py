"""`--terrain` on the command line (offline plan, usage errors): in-process, no vehicle."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests import dem_files
from tests.cli_inproc import run_inproc
from tests.dem_files import HOME_TEXT

pytestmark = pytest.mark.timeout(120)

PLAN = ["plan", "--from", "1000,0,20", "--rule", "px4-1.16", "--home", HOME_TEXT]


@pytest.fixture(scope="module")
def ridge(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("dem")
    return dem_files.geotiff(folder / "ridge.tif", dem_files.ridge(600, 538))


def test_plan_text_names_the_ridge_and_draws_the_ground(ridge: Path) -> None:
    run = run_inproc([*PLAN, "--terrain", str(ridge)])
    assert run.code == 0 and run.traceback is None, run.stderr
    out = run.stdout
    assert "Terrain:" in out and "10.0 m over the ground" in out and "DOES NOT CLEAR" in out
    assert "65 m above the destination clears" in out and "RTL_RETURN_ALT 65" in out
    assert "▒" in out  # the ground under the profile
    assert max(len(line) for line in out.splitlines()) <= 80


def test_plan_json_terrain_object(ridge: Path) -> None:
    run = run_inproc([*PLAN, "--terrain", str(ridge), "--json"])
    assert run.code == 0, run.stderr
    t = json.loads(run.stdout)["terrain"]
    assert {"min_clearance_m", "at_distance_m", "clears", "suggested_return_alt_m"} <= set(t)
    assert t["clears"] is False and t["suggested_return_alt_m"] == 65
    assert 560 <= t["at_distance_m"] <= 640 and t["min_clearance_m"] == pytest.approx(10)
    low = json.loads(run_inproc([*PLAN, "--terrain", str(ridge), "--json",
                                 "--terrain-margin", "5"]).stdout)["terrain"]
    assert low["clears"] is True and low["suggested_return_alt_m"] == 55
    plain = json.loads(run_inproc([*PLAN, "--json"]).stdout)
    assert "terrain" not in plain


def test_home_altitude_off_the_dem_is_named(tmp_path: Path) -> None:
    flat = dem_files.geotiff(tmp_path / "flat.tif", lambda n, e: 0 * n + 460.0)
    run = run_inproc([*PLAN, "--terrain", str(flat)])
    assert run.code == 0, run.stderr
    assert "WARNING:" in run.stdout and "28.0 m above the DEM's ground" in run.stdout


def test_a_directory_of_tiles(tmp_path: Path) -> None:
    dem_files.split_north(tmp_path / "a.tif", tmp_path / "b.tif", dem_files.ridge(600, 538), 600)
    run = run_inproc([*PLAN, "--terrain", str(tmp_path), "--json"])
    assert run.code == 0, run.stderr
    assert json.loads(run.stdout)["terrain"]["min_clearance_m"] == pytest.approx(10)


@pytest.mark.parametrize("case", ["no_home", "margin_alone", "not_a_dem", "outside",
                                  "accept_alone", "bad_margin", "sim_inside", "sim_missing",
                                  "set_params_no_dry_run"])
def test_usage_errors_are_one_line_exit_2(case: str, ridge: Path, tmp_path: Path) -> None:
    junk = tmp_path / "junk.tif"
    junk.write_text("hello\n")
    args, words = {
        "no_home": (["plan", "--from", "1000,0,20", "--terrain", str(ridge)], "--home"),
        "margin_alone": ([*PLAN, "--terrain-margin", "20"], "needs --terrain"),
        "not_a_dem": ([*PLAN, "--terrain", str(junk)], "not an elevation model"),
        "outside": (["plan", "--from", "3000,0,20", "--home", HOME_TEXT, "--terrain",
                     str(ridge)], "leaves the elevation model's cover"),
        "accept_alone": (["return", "--yes", "--accept-terrain"], "needs --terrain"),
        "bad_margin": ([*PLAN, "--terrain", str(ridge), "--terrain-margin", "-3"],
                       "--terrain-margin"),
        "sim_inside": (["sim", "--terrain", str(ridge), "--start", "600,0,10"],
                       "inside the terrain"),
        "sim_missing": (["sim", "--terrain", str(tmp_path / "none.tif")], "no such file"),
        "set_params_no_dry_run": (["set-params", "--return-alt", "80", "--yes", "--terrain",
                                   str(ridge)], "add --dry-run"),
    }[case]
    run = run_inproc(args)
    assert run.code == 2 and run.is_one_line_error(), (run.code, run.stderr, run.traceback)
    assert words in run.stderr


def test_checklist_terrain_step_loads_and_names_a_bad_field(tmp_path: Path) -> None:
    from rtlctl.checklist import load_checklist
    from rtlctl.checklist.model import TerrainClearanceStep

    good = tmp_path / "good.yaml"
    good.write_text("name: T\nsteps:\n  - terrain_clearance: {margin_m: 20, from: [800, 0, 20]}\n"
                    "  - terrain_clearance\n")
    first, second = load_checklist(good).steps
    assert isinstance(first, TerrainClearanceStep) and isinstance(second, TerrainClearanceStep)
    assert first.margin_m == 20 and first.start_offset == (800, 0, 20)
    assert second.margin_m == 15
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: T\nsteps:\n  - terrain_clearance: {margin: 20}\n")
    run = run_inproc(["check", str(bad), "--yes", "--terrain", "x.tif"])
    assert run.code == 2 and run.is_one_line_error() and "line 3" in run.stderr, run.stderr
    assert "margin_m" in run.stderr
