"""The must-show of issue 12 on `rtlctl sim --autopilot ardupilot`, end to end through MAVSDK:
the examples profile in ArduPilot's units read back by an independent pymavlink ground station,
`return --watch` flying the altitude `plan` predicts (cone, climb-min, above RTL_ALT, RTL_ALT)
to touchdown, and RTL_ALT_FINAL 5 ending as "holding at 5 m" (exit 0)."""

from __future__ import annotations

import asyncio
import csv
import io
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rtlctl.flows.returning import ReturnRequest, run_return
from rtlctl.flows.watch import LineOutput
from rtlctl.params.session import Context, SetRequest, run_set_params
from rtlctl.params.upload import Plan as UploadPlan
from rtlctl.vehicle import connect
from tests.conftest import SimFactory
from tests.ports import free_udp_port
from tests.pymavlink_gcs import gcs, read_param

os.environ.setdefault("MAVLINK20", "1")

pytestmark = pytest.mark.flight

REPO = Path(__file__).resolve().parent.parent
INT32 = 6


def rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_examples_profile_read_back_by_pymavlink_in_ardupilot_units(
    sim_factory: SimFactory,
) -> None:
    ports = [free_udp_port(), free_udp_port()]
    sim = sim_factory(autopilot="ardupilot", gcs_ports=ports, speedup=20)
    result = rtlctl("set-params", str(REPO / "examples/profiles/default.yaml"), "--yes",
                    "--connect", sim.connect_url)
    assert result.returncode == 0, result.stderr
    with gcs(ports[1]) as m:
        assert read_param(m, "RTL_ALT") == (4000.0, INT32)  # 40 m, C-cast: not 5.6e-42
        assert read_param(m, "RTL_LOIT_TIME") == (2000.0, INT32)  # 2 s
        assert read_param(m, "RTL_CONE_SLOPE") == (3.0, 9)


# Starts (N, E, UP from home) and values (`--set`, ArduPilot units) covering every branch of
# the rule: the cone near home, RTL_CLIMB_MIN, already above RTL_ALT, and RTL_ALT itself.
FLIGHTS: dict[str, tuple[tuple[float, float, float], dict[str, float]]] = {
    "cone-4m-out": ((4.0, 0.0, 8.0), {"RTL_CLIMB_MIN": 100}),  # the reference's 12 m case
    "cone-3m-out": ((0.0, 3.0, 2.0), {}),
    "climb-min": ((100.0, 0.0, 20.0), {"RTL_CLIMB_MIN": 500}),
    "climb-min-near-rtl-alt": ((-80.0, 60.0, 14.0), {"RTL_CLIMB_MIN": 300}),
    "above-rtl-alt": ((150.0, 0.0, 30.0), {}),
    "above-rtl-alt-cone-off": ((40.0, -30.0, 25.0), {"RTL_CONE_SLOPE": 0}),
    "rtl-alt": ((150.0, 0.0, 5.0), {}),
    "rtl-alt-30m": ((150.0, 0.0, 15.0), {"RTL_ALT": 3000}),
}


class Recorder(LineOutput):
    def __init__(self) -> None:
        super().__init__(as_json=True, stream=io.StringIO())

    def records(self) -> list[dict[str, Any]]:
        assert isinstance(self.stream, io.StringIO)
        return [json.loads(ln) for ln in self.stream.getvalue().splitlines()]


async def _set(vehicle: Any, url: str, values: dict[str, float]) -> None:
    async def yes(_plan: UploadPlan, _ctx: Context) -> bool:
        return True

    req = SetRequest(sets=[f"{k}={v:g}" for k, v in values.items()], connect_url=url,
                     timeout_s=10)
    report = await run_set_params(req, Context(), yes, vehicle=vehicle)
    assert report.ok, report.message


@pytest.mark.parametrize("name", list(FLIGHTS))
async def test_return_flies_the_planned_altitude_and_lands(
    sim_factory: SimFactory, tmp_path: Path, name: str
) -> None:
    start, values = FLIGHTS[name]
    # speedup 10: at 30 a loaded machine may start watching after most of the flight is over
    sim = sim_factory(autopilot="ardupilot", start=start, speedup=10)
    record = tmp_path / "flight.csv"
    out = Recorder()
    req = ReturnRequest(connect_url=sim.connect_url, watch=True, yes=True, as_json=True,
                        record=record, timeout_s=15)
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        if values:
            await _set(vehicle, sim.connect_url, values)
        code = await asyncio.wait_for(run_return(req, vehicle, output=out), timeout=90)
    records = out.records()
    first = records[0]
    assert first["event"] == "start" and first["rule"] == "arducopter-4.6"
    planned = float(first["planned_return_alt_m"])
    with record.open() as f:
        rows = list(csv.DictReader(f))
    # The altitude it flew home at: the level it climbed to (never above it), and every sample
    # of the homeward leg (at speedup 30 a 4 m leg may have none).
    peak = max(float(r["alt_rel_m"]) for r in rows)
    cruise = [float(r["alt_rel_m"]) for r in rows
              if r["phase"] == "RETURN" and float(r["distance_m"]) > 1.0]
    assert abs(peak - planned) <= 1.0, (planned, peak, code)
    if cruise:
        assert abs(statistics.median(cruise) - planned) <= 1.0, (planned, cruise)
    assert code == 0 and records[-1]["event"] == "summary", records[-1]
    assert "landed" in json.dumps(records[-1])


def test_the_flights_cover_every_branch() -> None:
    from rtlctl.core.arducopter_rtl import ArduCopterParams, target_altitude

    cases = set()
    for start, values in FLIGHTS.values():
        params = ArduCopterParams.from_ardupilot(values)
        d = (start[0] ** 2 + start[1] ** 2) ** 0.5
        cases.add(target_altitude(d, start[2], params).case.name)
    assert {"AP_CONE", "AP_CLIMB_MIN", "CURRENT_ALTITUDE", "AP_RTL_ALT"} <= cases, cases


def test_rtl_alt_final_5_ends_holding_at_5_m_exit_0(sim_factory: SimFactory) -> None:
    sim = sim_factory(autopilot="ardupilot", start=(120.0, 0.0, 20.0), speedup=10)
    set_result = rtlctl("set-params", "--final-alt", "5", "--yes", "--connect", sim.connect_url)
    assert set_result.returncode == 0, set_result.stderr
    result = rtlctl("return", "--watch", "--yes", "--connect", sim.connect_url)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "holding at 5 m" in result.stdout, result.stdout


def test_forced_fallback_flies_guided_lands_at_home_and_never_brakes(
    sim_factory: SimFactory,
) -> None:
    """MAVSDK's hold()/offboard.stop() send BRAKE on ArduCopter, after which it refuses to arm
    until GUIDED: the fallback must end landed (or in LOITER), never in BRAKE."""
    ports = [free_udp_port(), free_udp_port()]
    sim = sim_factory(autopilot="ardupilot", gcs_ports=ports, start=(120.0, 30.0, 18.0),
                      speedup=10)
    result = rtlctl("return", "--watch", "--fallback", "force", "--yes", "--json",
                    "--connect", sim.connect_url)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr
    summary = [json.loads(ln) for ln in result.stdout.splitlines() if ln.startswith("{")][-1]
    assert summary["event"] == "summary" and "landed" in json.dumps(summary)
    modes = [ln for ln in sim.log_lines() if ln.startswith("mode ")]
    assert "mode GUIDED" in modes and "mode BRAKE" not in modes, modes
    sim.wait_for(r"disarmed", 60)  # the land detector disarms a little after the touchdown
    with gcs(ports[1]) as m:  # an independent look at the vehicle afterwards
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert hb is not None and hb.custom_mode != 17  # not BRAKE
        assert not hb.base_mode & 128  # disarmed: landed
        pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=5)
        if pos is not None:  # streams may stay off for this link: the log is the proof then
            assert abs(pos.relative_alt) < 500


def test_check_steps_work_unchanged_and_name_the_autopilot(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim = sim_factory(autopilot="ardupilot", speedup=20)
    applied = rtlctl("set-params", str(REPO / "examples/profiles/default.yaml"), "--yes",
                     "--connect", sim.connect_url)
    assert applied.returncode == 0, applied.stderr
    checklist = tmp_path / "ap.yaml"
    checklist.write_text(
        "name: ArduCopter preflight\nsteps:\n"
        f"  - params: {REPO / 'examples/profiles/default.yaml'}\n"
        "  - return_available: {allow_fallback: false}\n"
        "  - return_altitude: {min_m: 39, max_m: 41, from: [150, 0, 20]}\n"
        "  - armed: false\n")
    result = rtlctl("check", str(checklist), "--json", "--connect", sim.connect_url)
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["status"] == "pass" and report["counts"]["fail"] == 0
    assert report["vehicle"]["firmware"] == "ArduCopter 4.6.3"
    text = rtlctl("check", str(checklist), "--connect", sim.connect_url)
    assert "ArduCopter 4.6.3" in text.stdout.splitlines()[0]


def test_return_to_the_rally_point_ap_rally_picks(sim_factory: SimFactory, tmp_path: Path) -> None:
    """AP_Rally: the nearest rally point within RALLY_LIMIT_KM, closer than home — planned,
    flown and landed there (exit 0)."""
    sim = sim_factory(autopilot="ardupilot", start=(150.0, 0.0, 20.0), speedup=10)
    rally = tmp_path / "rally.yaml"
    rally.write_text("points:\n  - {north_m: 120, east_m: 40, up_m: 25}\n")
    uploaded = rtlctl("rally", "set", str(rally), "--yes", "--connect", sim.connect_url)
    assert uploaded.returncode == 0, uploaded.stderr
    plan = rtlctl("plan", "--json", "--connect", sim.connect_url)
    assert plan.returncode == 0, plan.stderr
    doc = json.loads(plan.stdout)
    assert doc["plan"]["return_altitude_m"] == pytest.approx(25.0)
    result = rtlctl("return", "--watch", "--yes", "--connect", sim.connect_url)
    assert result.returncode == 0, result.stdout[-1500:] + result.stderr
    assert "landed 0.0 m from rally point 1" in result.stdout, result.stdout[-800:]


def test_no_rtl_copter_falls_back_to_guided_lands_at_home_and_never_brakes(
    sim_factory: SimFactory,
) -> None:
    """An ArduCopter built without RTL refuses mode 6 ("No such mode"): the automatic fallback
    (no --fallback force) must notice, fly the plan in GUIDED, land at home and never BRAKE."""
    sim = sim_factory(autopilot="ardupilot", no_rtl=True, start=(120.0, 30.0, 18.0), speedup=10)
    result = rtlctl("return", "--watch", "--yes", "--json", "--connect", sim.connect_url)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr
    summary = [json.loads(ln) for ln in result.stdout.splitlines() if ln.startswith("{")][-1]
    assert summary["event"] == "summary" and "landed" in json.dumps(summary), summary
    modes = [ln for ln in sim.log_lines() if ln.startswith("mode ")]
    assert "mode GUIDED" in modes and "mode BRAKE" not in modes, modes
    assert "mode RTL" not in modes, modes
    sim.wait_for(r"disarmed", 60)  # the land detector disarms a little after the touchdown


def test_no_rtl_copter_with_fallback_never_refuses_naming_the_missing_rtl(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory(autopilot="ardupilot", no_rtl=True, start=(120.0, 30.0, 18.0), speedup=10)
    result = rtlctl("return", "--watch", "--yes", "--fallback", "never",
                    "--connect", sim.connect_url)
    assert result.returncode == 4, result.stdout[-1000:] + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "No such mode 6" in lines[0] and "--fallback auto" in lines[0]
    modes = [ln for ln in sim.log_lines() if ln.startswith("mode ")]
    assert "mode GUIDED" not in modes and "mode BRAKE" not in modes, modes
