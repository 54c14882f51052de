"""`--terrain` end to end: plan and return against `rtlctl sim --terrain` over real UDP.

The sim starts 800 m north of home at 20 m; a ridge 400 m north rises 70 m above home, so the
default RTL_RETURN_ALT 60 flies into it, and the suggested altitude clears it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests import dem_files
from tests.conftest import SimFactory, SimProcess, wait_until
from tests.test_return import Cli, commands_sent

pytestmark = [pytest.mark.flight, pytest.mark.timeout(300)]

START = (800, 0, 20)


def ridge_dem(tmp_path: Path) -> Path:
    return dem_files.geotiff(tmp_path / "ridge.tif", dem_files.ridge(400, 558), north_m=1200)


def terrain_sim(sim_factory: SimFactory, dem: Path, **kwargs: Any) -> SimProcess:
    return sim_factory(vehicle="mc", start=START, speedup=20,
                       extra_args=["--terrain", str(dem)], **kwargs)


def online_plan(sim: SimProcess, dem: Path) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, "-m", "rtlctl", "plan", "--json", "--connect", sim.connect_url,
         "--terrain", str(dem)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return dict(json.loads(out.stdout))


def test_return_into_the_ridge_is_refused_then_collides(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    dem = ridge_dem(tmp_path)
    sim = terrain_sim(sim_factory, dem)
    terrain = online_plan(sim, dem)["terrain"]
    assert not terrain["clears"] and terrain["min_clearance_m"] < 0
    assert terrain["suggested_return_alt_m"] == 85
    refused = Cli("return", "--yes", "--json", "--connect", sim.connect_url, "--terrain",
                  str(dem))
    code, err = refused.finish(120)
    assert code == 4 and err.count("\n") == 1, err
    assert "85 m clears it (set RTL_RETURN_ALT 85)" in err and "--accept-terrain" in err
    assert commands_sent(sim) == []
    anyway = Cli("return", "--yes", "--json", "--watch", "--connect", sim.connect_url,
                 "--terrain", str(dem), "--accept-terrain", "--timeout", "20")
    code, err = anyway.finish(240)
    sim.wait_for(r"terrain collision", 30)
    sim.wait_for(r"statustext Critical failure detected: lockdown", 30)
    sim.wait_for(r"^disarmed", 30)
    assert code != 0
    assert any(r.get("event") == "warning" and "terrain" in json.dumps(r)
               for r in anyway.records()), anyway.lines[-10:]
    state = sim.state()
    assert state["armed"] is False


def test_the_suggested_altitude_clears_and_lands(sim_factory: SimFactory, tmp_path: Path) -> None:
    dem = ridge_dem(tmp_path)
    sim = terrain_sim(sim_factory, dem)
    suggested = online_plan(sim, dem)["terrain"]["suggested_return_alt_m"]
    assert "RTL_RETURN_ALT" in sim.send(f"param RTL_RETURN_ALT {suggested:g}")
    assert online_plan(sim, dem)["terrain"]["clears"]
    cli = Cli("return", "--yes", "--json", "--watch", "--connect", sim.connect_url,
              "--terrain", str(dem))
    code, err = cli.finish(240)
    assert code == 0, err
    assert not any("terrain collision" in ln for ln in sim.log_lines())


CHECKLIST = """name: Terrain
steps:
  - name: Return over the ridge
    terrain_clearance: {margin_m: 15, from: [800, 0, 20]}
"""


def test_check_step_terrain_clearance(sim_factory: SimFactory, tmp_path: Path) -> None:
    """On the ground at home, a return planned from 800 m out fails over the ridge, then passes
    with RTL_RETURN_ALT at the suggested altitude; without --terrain the checklist is exit 2."""
    dem = ridge_dem(tmp_path)
    checklist = tmp_path / "terrain.yaml"
    checklist.write_text(CHECKLIST)
    sim = sim_factory(vehicle="mc", speedup=20, extra_args=["--terrain", str(dem)])

    def check(*extra: str) -> tuple[int, dict[str, Any], str]:
        out = subprocess.run(
            [sys.executable, "-m", "rtlctl", "check", str(checklist), "--yes", "--json",
             "--connect", sim.connect_url, *extra], capture_output=True, text=True, timeout=120)
        return out.returncode, json.loads(out.stdout) if out.stdout.strip() else {}, out.stderr

    code, _, err = check()
    assert code == 2 and "--terrain FILE" in err and err.count("\n") == 1
    code, report, err = check("--terrain", str(dem))
    assert code == 1, err
    step = report["steps"][0]
    assert step["type"] == "terrain_clearance" and step["status"] == "fail"
    assert "85 m clears it" in step["message"]
    assert "RTL_RETURN_ALT" in sim.send("param RTL_RETURN_ALT 85")
    code, report, err = check("--terrain", str(dem))
    assert code == 0, (err, report["steps"][0])


def test_set_params_dry_run_terrain(sim_factory: SimFactory, tmp_path: Path) -> None:
    """The dry run's values checked over the ridge: 85 m clears, the vehicle's own does not;
    --terrain without --dry-run is exit 2 with nothing written."""
    dem = ridge_dem(tmp_path)
    sim = terrain_sim(sim_factory, dem)

    def dry(*extra: str) -> tuple[int, dict[str, Any], str]:
        out = subprocess.run(
            [sys.executable, "-m", "rtlctl", "set-params", "--json", "--connect",
             sim.connect_url, "--terrain", str(dem), *extra],
            capture_output=True, text=True, timeout=120)
        return out.returncode, json.loads(out.stdout) if out.stdout.strip() else {}, out.stderr

    code, doc, err = dry("--dry-run", "--return-alt", "85")
    assert code == 0, err
    assert doc["terrain"]["checked"] and doc["terrain"]["clears"], doc["terrain"]
    code, doc, err = dry("--dry-run", "--return-alt", "40")
    assert code == 0, err
    assert doc["terrain"]["clears"] is False and doc["terrain"]["suggested_return_alt_m"] == 85
    code, _doc, err = dry("--yes", "--return-alt", "85")
    assert code == 2 and "add --dry-run" in err
    assert not any(ln.startswith("param_set") for ln in sim.log_lines())


def test_arducopter_terrain_following_clears_the_ridge(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    """ArduCopter over `sim --terrain`: RTL_ALT_TYPE 0 (30 m above home) flies into a 70 m
    ridge, as the plan says; RTL_ALT_TYPE 1 keeps 30 m above the DEM and lands at home."""
    dem = dem_files.geotiff(tmp_path / "tent.tif", dem_files.tent(400, 70, 0.12), north_m=1200)
    sim = sim_factory(vehicle="mc", autopilot="ardupilot", start=START, speedup=20,
                      extra_args=["--terrain", str(dem)])
    sim.send("param RTL_ALT 3000")
    above_home = online_plan(sim, dem)["terrain"]
    assert not above_home["follows_terrain"] and not above_home["clears"]
    sim.send("param RTL_ALT_TYPE 1")
    following = online_plan(sim, dem)["terrain"]
    assert following["follows_terrain"] and following["clears"], following
    assert following["min_clearance_m"] == pytest.approx(30, abs=0.5)
    cli = Cli("return", "--yes", "--json", "--watch", "--connect", sim.connect_url,
              "--terrain", str(dem))
    code, err = cli.finish(240)
    assert code == 0, (err, cli.lines[-5:])
    assert not any("terrain collision" in ln for ln in sim.log_lines())


def test_watch_terrain_warns_before_the_collision(sim_factory: SimFactory, tmp_path: Path) -> None:
    """`watch --terrain` follows a failsafe Return into the ridge: the terrain-clearance
    warning shows before the ground is hit."""
    dem = ridge_dem(tmp_path)
    sim = terrain_sim(sim_factory, dem)
    cli = Cli("watch", "--json", "--connect", sim.connect_url, "--terrain", str(dem),
              "--timeout", "20")
    wait_until(lambda: cli.lines, 60, what="watch waiting for Return")  # its first note
    sim.send("battery-critical")  # PX4's failsafe Return, straight at the ridge
    code, _err = cli.finish(240)
    sim.wait_for(r"terrain collision", 30)
    warnings = [r for r in cli.records() if r.get("event") == "warning"]
    assert any("terrain margin" in json.dumps(r) for r in warnings), cli.lines[-10:]
    assert code != 0
