"""`rtlctl plan` offline with --rally/--mission (QGC .plan, rtlctl YAML): the destination, why,
and the JSON shape; bad input exits 2 with one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rtlctl.core.returnlogic import offset_deg

HOME = (47.397742, 8.545594, 488.0)


def rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtlctl", *args], capture_output=True, text=True, timeout=60
    )


def plan_json(*args: str) -> dict[str, Any]:
    proc = rtlctl("plan", *args, "--json")
    assert proc.returncode == 0, proc.stderr
    return dict(json.loads(proc.stdout))


def ll(north_m: float, east_m: float) -> list[float]:
    lat, lon = offset_deg(HOME[0], HOME[1], north_m, east_m)
    return [lat, lon]


def qgc_plan(tmp_path: Path, rally: list[list[float]], items: list[dict[str, Any]]) -> Path:
    doc = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": rally, "version": 2},
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 12,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": list(HOME),
            "vehicleType": 2,
            "version": 2,
        },
    }
    path = tmp_path / "field.plan"
    path.write_text(json.dumps(doc))
    return path


def simple(seq: int, command: int, north: float, east: float, alt: float) -> dict[str, Any]:
    lat, lon = ll(north, east)
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": alt,
        "AltitudeMode": 1,
        "autoContinue": True,
        "command": command,
        "doJumpId": seq + 1,
        "frame": 3,
        "params": [0, 0, 0, 0, lat, lon, alt],
        "type": "SimpleItem",
    }


LANDING = [
    simple(0, 22, 0, 0, 20),
    simple(1, 16, 300, 300, 40),
    {
        "autoContinue": True,
        "command": 189,
        "doJumpId": 3,
        "frame": 2,
        "params": [0, 0, 0, 0, 0, 0, 0],
        "type": "SimpleItem",
    },
    simple(3, 16, -60, 500, 20),
    simple(4, 21, 0, 500, 0),
]


def profile(tmp_path: Path, rtl_type: int) -> Path:
    path = tmp_path / "p.yaml"
    path.write_text(f"params:\n  RTL_TYPE: {rtl_type}\n  RTL_RETURN_ALT: 30\n")
    return path


def test_rally_from_a_qgc_plan_names_the_closer_point(tmp_path: Path) -> None:
    plan = qgc_plan(tmp_path, [[*ll(0, 300), 0], [*ll(90, 0), 20]], [])
    report = plan_json("--from", "150,0,15", "--rally", str(plan), "--rule", "px4-1.16")
    dest = report["plan"]["destination"]
    assert dest["kind"] == "rally" and dest["index"] == 1
    assert dest["reason"] == "rally point 2, 60 m away, closer than home at 150 m"
    assert set(dest) >= {
        "kind",
        "index",
        "lat_deg",
        "lon_deg",
        "alt_amsl_m",
        "north_m",
        "east_m",
        "distance_m",
        "reason",
    }
    assert dest["alt_amsl_m"] == pytest.approx(HOME[2] + 20, abs=0.01)
    assert dest["north_m"] == pytest.approx(90, abs=0.05) and dest["distance_m"] == pytest.approx(
        60, abs=0.05
    )
    assert report["plan"]["return_altitude_above_home_m"] == pytest.approx(
        report["plan"]["return_altitude_m"] + 20, abs=0.01
    )
    text = rtlctl("plan", "--from", "150,0,15", "--rally", str(plan), "--rule", "px4-1.16")
    assert "Destination:     rally point 2, 60 m away, closer than home at 150 m" in text.stdout


@pytest.mark.parametrize(("rtl_type", "kind"), [(0, "home"), (1, "mission_land"), (3, "home")])
def test_mission_landing_per_rtl_type(tmp_path: Path, rtl_type: int, kind: str) -> None:
    plan = qgc_plan(tmp_path, [], LANDING)
    report = plan_json(
        "--from",
        "250,0,30",
        "--mission",
        str(plan),
        "--profile",
        str(profile(tmp_path, rtl_type)),
        "--rule",
        "px4-1.16",
    )
    dest = report["plan"]["destination"]
    assert dest["kind"] == kind
    if kind == "mission_land":
        assert dest["path"] == "mission_landing" and dest["landing_items"] == [3, 4]
        assert report["plan"]["phases"][-2]["phase"] == "LAND"


def test_rtl_type_2_predicts_the_mission_path_not_a_home_return(tmp_path: Path) -> None:
    plan = qgc_plan(tmp_path, [], LANDING)
    args = [
        "--from",
        "300,300,40",
        "--mission",
        str(plan),
        "--rule",
        "px4-1.16",
        "--profile",
        str(profile(tmp_path, 2)),
    ]
    dest = plan_json(*args)["plan"]["destination"]
    assert dest["path"] == "mission_forward" and dest["kind"] == "mission_land"
    assert dest["mission_items"] == [0, 1, 3, 4]  # from the current item (0 offline)
    text = rtlctl("plan", *args).stdout
    assert "Path:            follows the mission through items 0, 1, 3, 4" in text


def test_rally_yaml_from_home_needs_no_home(tmp_path: Path) -> None:
    path = tmp_path / "rally.yaml"
    path.write_text("points:\n  - {north_m: 90, east_m: 0, up_m: 20}\n")
    dest = plan_json("--from", "150,0,15", "--rally", str(path))["plan"]["destination"]
    assert dest["kind"] == "rally" and dest["up_m"] == pytest.approx(20)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--rally", "{abs}"], "say where home is with --home LAT,LON,ALT_AMSL"),
        (["--rally", "{abs}", "--home", "91,0,0"], "--home '91,0,0': latitude within ±90"),
        (["--rally", "{abs}", "--home", "x"], "expected LAT,LON,ALT_AMSL"),
        (["--rally", "nope.plan"], "no such file"),
    ],
)
def test_bad_offline_destination_input_exits_2(tmp_path: Path, args: list[str], words: str) -> None:
    path = tmp_path / "abs.yaml"
    path.write_text(f"points:\n  - {{lat_deg: {ll(90, 0)[0]}, lon_deg: {HOME[1]}, alt_m: 20}}\n")
    args = [a.replace("{abs}", str(path)) for a in args]
    proc = rtlctl("plan", "--from", "150,0,15", *args)
    assert proc.returncode == 2, proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in proc.stderr


def test_online_only_options_are_refused(tmp_path: Path) -> None:
    proc = rtlctl("plan", "--rally", "x.plan", "--connect", "udpin://127.0.0.1:9")
    assert proc.returncode == 2 and "--rally/--mission/--home are for offline plans" in (
        proc.stderr
    )
