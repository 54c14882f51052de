"""`rtlctl rally set|get|clear` end to end: the real CLI and MAVSDK against `rtlctl sim`.

What rtlctl left on the vehicle is checked independently: the sim's own store (`rally` control
line) and a plain pymavlink download (tests/mission_raw_gcs.py), never rtlctl's adapter.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.cli_inproc import run_inproc
from tests.conftest import REPO, SimFactory, SimProcess
from tests.mission_raw_gcs import RawGcs, rally_item
from tests.ports import free_udp_port

pytestmark = pytest.mark.timeout(120)
HOME = (47.397742, 8.545594, 488.0)  # the sim's default home
RALLY = 2

YAML_FILE = """\
points:
  - {lat_deg: 47.3987, lon_deg: 8.5456, alt_m: 30, frame: home}
  - {north_m: 120, east_m: -40, up_m: 25}
  - {lat_deg: 47.3967, lon_deg: 8.5466, alt_m: 520.5, frame: amsl}
"""

PLAN_FILE: dict[str, Any] = {  # a QGroundControl .plan (JSON)
    "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
    "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15,
                "hoverSpeed": 5, "plannedHomePosition": [47.397742, 8.545594, 488],
                "items": [{"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True,
                           "doJumpId": 1, "params": [0, 0, 0, None, 47.3978, 8.5456, 20]}]},
    "geoFence": {"version": 2, "circles": [], "polygons": []},
    "rallyPoints": {"version": 2, "points": [[47.3990, 8.5460, 35], [47.3960, 8.5440, 40.5]]},
}


def rtlctl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL, cwd=str(REPO))


def sim_rally(sim: SimProcess) -> list[dict[str, Any]]:
    return list(json.loads(sim.send("rally"))["rally"])


def uploads_in_log(sim: SimProcess, since: int = 0) -> list[str]:
    return [ln for ln in sim.log_lines()[since:] if ln.startswith(("mission_count",
                                                                   "mission_clear"))]


def one_line_error(proc: subprocess.CompletedProcess[str]) -> str:
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr, proc.stderr
    assert lines and lines[-1].startswith("rtlctl: "), proc.stderr
    return lines[-1]


def test_yaml_round_trip_checked_on_the_sim(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory()
    src = tmp_path / "field.yaml"
    src.write_text(YAML_FILE)
    proc = rtlctl("rally", "set", str(src), "--yes", "--json", "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["result"] == "applied" and doc["ok"] and doc["previous"] == []
    assert [p["frame"] for p in doc["final"]] == [3, 3, 0]
    stored = sim_rally(sim)
    assert [p["frame"] for p in stored] == [3, 3, 0]
    assert stored[0]["x"] == 473987000 and stored[0]["y"] == 85456000
    assert stored[1]["alt_m"] == pytest.approx(25.0)
    assert stored[1]["lat_deg"] == pytest.approx(HOME[0] + math.degrees(120 / 6371000), abs=2e-7)
    assert stored[2]["alt_m"] == pytest.approx(520.5)
    with RawGcs(sim.gcs_port) as gcs:
        raw = gcs.download(RALLY)
    assert [(r.frame, r.command) for r in raw] == [(3, 5100), (3, 5100), (0, 5100)]

    out = tmp_path / "back.yaml"
    proc = rtlctl("rally", "get", "-o", str(out), "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    mark = sim.mark()
    proc = rtlctl("rally", "set", str(out), "--yes", "--json", "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["result"] == "no-change"  # the file round-trips exactly
    assert uploads_in_log(sim, mark) == []


def test_plan_round_trip_keeps_the_rest_of_the_plan(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim = sim_factory()
    src = tmp_path / "survey.plan"
    src.write_text(json.dumps(PLAN_FILE))
    proc = rtlctl("rally", "set", str(src), "--yes", "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    with RawGcs(sim.gcs_port) as gcs:
        raw = gcs.download(RALLY)
        assert gcs.download(0) == []  # the plan's mission was not uploaded
    assert [(r.frame, r.x, r.y, r.z) for r in raw] == [
        (3, 473990000, 85460000, 35.0), (3, 473960000, 85440000, 40.5)]

    out = tmp_path / "crew.plan"  # an existing plan: its mission must survive
    out.write_text(json.dumps({**PLAN_FILE, "rallyPoints": {"version": 2, "points": []}}))
    proc = rtlctl("rally", "get", "-o", str(out), "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    plan = json.loads(out.read_text())
    assert plan["fileType"] == "Plan" and plan["mission"]["items"] == PLAN_FILE["mission"]["items"]
    assert plan["rallyPoints"]["points"] == PLAN_FILE["rallyPoints"]["points"]

    fresh = tmp_path / "fresh.plan"
    proc = rtlctl("rally", "get", "-o", str(fresh), "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    plan = json.loads(fresh.read_text())
    assert plan["groundStation"] == "rtlctl" and plan["version"] == 1
    assert plan["mission"]["items"] == [] and plan["mission"]["plannedHomePosition"][2] == 488
    assert plan["rallyPoints"] == {"version": 2, "points": PLAN_FILE["rallyPoints"]["points"]}


def _bad_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    def w(name: str, text: str) -> Path:
        p = tmp / name
        p.write_text(text)
        return p

    pt = "  - {lat_deg: 47.39, lon_deg: 8.54, alt_m: 30, frame: home}\n"
    big = tmp / "big.yaml"
    big.write_text("points:\n" + "#" * 1_100_000 + "\n")
    (tmp / "adir.yaml").mkdir()
    return {
        "missing": (tmp / "nope.yaml", "no such file"),
        "not a file": (tmp / "adir.yaml", "is a directory"),
        "too big": (big, "larger than 1 MiB"),
        "bad yaml": (w("bad.yaml", "points: [\n  - {lat_deg: 47\n"), "YAML"),
        "bad json": (w("bad.plan", '{"fileType": "Plan", "rallyPoints": {'), "JSON"),
        "no points": (w("empty.yaml", "points: []\n"), "no rally points"),
        "lat 91": (w("lat.yaml", "points:\n  - {lat_deg: 91, lon_deg: 8.5, alt_m: 30}\n"),
                   "latitude 91"),
        "lon 181": (w("lon.plan", json.dumps({"rallyPoints": {"version": 2,
                                                              "points": [[47, 181, 30]]}})),
                    "longitude 181"),
        "nan alt": (w("nan.yaml", "points:\n  - {lat_deg: 47, lon_deg: 8.5, alt_m: .nan}\n"),
                    "finite"),
        "unknown frame": (w("frame.yaml", "points:\n  - {lat_deg: 47, lon_deg: 8.5, alt_m: 3, "
                                          "frame: terrain}\n"), "unknown frame"),
        "not a number": (w("str.yaml", "points:\n  - {lat_deg: 47, lon_deg: 8.5, alt_m: 30m}\n"),
                         "not a number"),
        "too many": (w("many.yaml", "points:\n" + pt * 33), "at most 32"),
    }


def test_bad_files_exit_2_and_upload_nothing(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory()
    sim.send("rally 47.3990,8.5460,35,3")
    cases = _bad_files(tmp_path)
    for name, (path, expect) in cases.items():  # in-process: these stop before connecting
        run = run_inproc(["rally", "set", str(path), "--yes", "-c", sim.connect_url, "-t", "5"])
        assert run.code == 2 and run.is_one_line_error(), (name, run.stderr, run.traceback)
        assert expect in run.stderr, (name, run.stderr)
    # a point from home needs the vehicle's home: exit 2 after connecting, still nothing sent
    rel = tmp_path / "rel.yaml"
    rel.write_text("points:\n  - {north_m: 100, east_m: 0, up_m: 30}\n")
    assert sim.send("clear-home") == "ok clear-home"
    proc = rtlctl("rally", "set", str(rel), "--yes", "--json", "-c", sim.connect_url)
    assert proc.returncode == 2, proc.stderr
    assert "no home position" in one_line_error(proc)
    assert json.loads(proc.stdout)["result"] == "invalid"
    # without a terminal and without --yes: exit 2 before connecting
    proc = rtlctl("rally", "set", str(rel), "-c", sim.connect_url)
    assert proc.returncode == 2 and "--yes" in one_line_error(proc)
    assert uploads_in_log(sim) == []
    assert [round(p["lat_deg"], 4) for p in sim_rally(sim)] == [47.399]


def test_refused_upload_keeps_and_corrupted_store_restores(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim = sim_factory()
    sim.send("rally 47.3990,8.5460,35,3;47.3960,8.5440,520,0")
    before = sim_rally(sim)
    src = tmp_path / "new.yaml"
    src.write_text(YAML_FILE)

    assert sim.send("refuse-next-mission DENIED").startswith("ok")
    proc = rtlctl("rally", "set", str(src), "--yes", "--json", "-c", sim.connect_url)
    assert proc.returncode == 4, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["result"] == "refused" and "DENIED" in doc["message"]
    assert "DENIED" in one_line_error(proc)
    assert sim_rally(sim) == before

    assert sim.send("corrupt-next-mission").startswith("ok")
    mark = sim.mark()
    proc = rtlctl("rally", "set", str(src), "--yes", "--json", "-c", sim.connect_url)
    assert proc.returncode == 4, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["result"] == "rolled-back", doc
    assert "restored the previous 2" in one_line_error(proc)
    assert len(uploads_in_log(sim, mark)) == 2  # the new set, then the previous one back
    assert sim_rally(sim) == before
    with RawGcs(sim.gcs_port) as gcs:
        assert [(r.frame, r.x) for r in gcs.download(RALLY)] == [(3, 473990000), (0, 473960000)]


def test_link_lost_during_upload_exit_7(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory(latency_ms=300)
    src = tmp_path / "new.yaml"
    src.write_text(YAML_FILE)
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "rally", "set", str(src), "--yes", "--json", "-c",
         sim.connect_url, "-t", "4"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL, text=True, cwd=str(REPO))
    try:
        sim.wait_for(r"^mission_count rally 3", 30)
        sim.send("cut-link 120")
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 7, err
    assert "Traceback" not in err and "link lost" in err
    doc = json.loads(out)
    assert doc["result"] == "link-lost" and doc["final"] is None
    assert len(doc["previous"]) == 0


def test_frame6_point_is_rewritten_as_frame3(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory()
    with RawGcs(sim.gcs_port) as gcs:  # put it there with plain pymavlink, as a GCS might
        assert gcs.upload([rally_item(47.3990, 8.5460, 35.0, 6)], RALLY) == 0
    proc = rtlctl("rally", "get", "--json", "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["points"][0]["frame"] == 6 and not doc["points"][0]["return_safe"]
    assert any("frame 6" in w for w in doc["warnings"])
    f6 = tmp_path / "f6.yaml"
    assert rtlctl("rally", "get", "-o", str(f6), "-c", sim.connect_url).returncode == 0
    assert "frame 6" in f6.read_text()
    proc = rtlctl("rally", "set", str(f6), "--yes", "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    with RawGcs(sim.gcs_port) as gcs:
        (raw,) = gcs.download(RALLY)
    assert (raw.frame, raw.x, raw.y, raw.z) == (3, 473990000, 85460000, 35.0)
    # a file that says frame 6 outright is written as frame 3 too, with a warning
    num = tmp_path / "num.yaml"
    num.write_text("points:\n  - {lat_deg: 47.3991, lon_deg: 8.5460, alt_m: 35, frame: 6}\n")
    proc = rtlctl("rally", "set", str(num), "--yes", "-c", sim.connect_url)
    assert proc.returncode == 0 and "written as frame 3" in proc.stderr
    assert [p["frame"] for p in sim_rally(sim)] == [3]


def test_dry_run_and_clear(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory()
    sim.send("rally 47.3990,8.5460,35,3")
    src = tmp_path / "new.yaml"
    src.write_text(YAML_FILE + "  - {lat_deg: 47.397745, lon_deg: 8.545594, alt_m: 5}\n")
    proc = rtlctl("rally", "set", str(src), "--dry-run", "--json", "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["result"] == "dry-run" and len(doc["requested"]) == 4
    assert any("PX4 1.14+ ignores" in w for w in doc["warnings"])  # 0.3 m from home
    assert uploads_in_log(sim) == []
    proc = rtlctl("rally", "clear", "-c", sim.connect_url)
    assert proc.returncode == 2 and "--yes" in one_line_error(proc)
    proc = rtlctl("rally", "clear", "--yes", "--json", "-c", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["result"] == "cleared"
    assert sim_rally(sim) == []
    proc = rtlctl("rally", "get", "-c", f"udpin://127.0.0.1:{free_udp_port()}", "-t", "0.5")
    assert proc.returncode == 3 and "no vehicle" in one_line_error(proc)
