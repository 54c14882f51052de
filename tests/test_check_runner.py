"""The checklist runner on an in-memory probe: verdicts, stop_on_fail, confirm, wait, reports."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TypedDict, Unpack

import pytest

from rtlctl.base.errors import RefusedError
from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, Snapshot, VtolState
from rtlctl.base.waypoints import Mission, RallyPoint
from rtlctl.checklist import (
    Checklist,
    CheckReport,
    RunOptions,
    Status,
    parse_checklist,
    run_checklist,
)
from rtlctl.checklist.junit import junit_xml, write_junit
from rtlctl.checklist.params_check import ParamRow
from rtlctl.checklist.render import step_line, verdict_line
from rtlctl.checklist.return_checks import ReturnSupport
from rtlctl.checklist.runner import Ask
from rtlctl.core.planning import VehicleFacts, report_from_offset
from rtlctl.core.returnlogic import Airframe, offset_deg, version_for_release
from tests.snapshot_fields import SnapshotChanges

HOME = GeoPoint(47.397742, 8.545594, 488.0)
REPO = Path(__file__).resolve().parent.parent


def snapshot(**changes: Unpack[SnapshotChanges]) -> Snapshot:
    base = Snapshot(
        time_s=0.0, connected=True, position=HOME, alt_rel_m=0.0, home=HOME,
        velocity_ned_m_s=(0.0, 0.0, 0.0), flight_mode=FlightMode.HOLD, armed=False,
        in_air=False, landed_state=LandedState.ON_GROUND, vtol_state=VtolState.UNDEFINED,
        battery_percent=95.0, battery_voltage_v=16.4, gps_fix_type=3, satellites=12, hdop=0.8,
        heartbeat_age_s=0.3, link_loss_percent=0.0,
    )
    return replace(base, **changes)


class FakeProbe:
    def __init__(
        self, snap: Snapshot | None = None, *, params: dict[str, float] | None = None,
        support: ReturnSupport | None = None, rows: list[ParamRow] | None = None,
        refuse_apply: bool = False, rally: Sequence[RallyPoint] = (),
        mission: Mission | None = None,
    ) -> None:
        """Each keyword left out (None) takes the probe's default."""
        self.snap = snap or snapshot()
        self.params: dict[str, float] = dict(params if params is not None else {
            "RTL_RETURN_ALT": 30.0, "RTL_DESCEND_ALT": 10.0, "RTL_LAND_DELAY": 0.0,
            "RTL_MIN_DIST": 10.0, "RTL_CONE_ANG": 45, "NAV_ACC_RAD": 2.0,
        })
        self.support = support or ReturnSupport(True, "PX4 1.16.0", True, "PX4")  # never falsy
        self.rows = list(rows if rows is not None else [
            ParamRow("RTL_RETURN_ALT", "40", "40", True),
        ])
        self.applied: list[Path] = []
        self.refuse_apply = refuse_apply
        self.rally = tuple(rally)
        self.mission = mission
        self.facts_ = VehicleFacts("PX4", version_for_release(1, 16, 0), Airframe.MC)

    def snapshot(self) -> Snapshot:
        return self.snap

    async def facts(self) -> VehicleFacts:
        return self.facts_

    async def return_support(self) -> ReturnSupport:
        assert isinstance(self.support, ReturnSupport)
        return self.support

    async def plan_params(self) -> dict[str, float]:
        return self.params

    async def compare_profile(self, profile: Path) -> list[ParamRow]:
        return self.rows

    async def stored_places(self) -> tuple[tuple[RallyPoint, ...], Mission | None]:
        return self.rally, self.mission

    async def apply_profile(self, profile: Path) -> str:
        if self.refuse_apply:
            raise RefusedError("applying p.yaml failed: the vehicle refused RTL_RETURN_ALT")
        self.applied.append(profile)
        self.rows = [replace(r, have=r.want, matches=True) for r in self.rows]
        return "applied p.yaml: 1 written"


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    async def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def checklist(tmp_path: Path, steps: str, stop: bool = False) -> Checklist:
    (tmp_path / "p.yaml").write_text((REPO / "examples/profiles/default.yaml").read_text())
    text = f"name: T\nstop_on_fail: {'true' if stop else 'false'}\nsteps:\n{steps}"
    return parse_checklist(text, tmp_path / "t.yaml")


async def run(tmp_path: Path, steps: str, probe: FakeProbe, stop: bool = False,
              assume_yes: bool = False, ask: Ask | None = None) -> CheckReport:
    clock = FakeClock()
    options = RunOptions(assume_yes=assume_yes, ask=ask, sleep=clock.sleep, clock=clock)
    return await run_checklist(checklist(tmp_path, steps, stop), probe, options)


far = offset_deg(HOME.lat_deg, HOME.lon_deg, 150.0, 0.0)
AIRBORNE = GeoPoint(far[0], far[1], HOME.alt_amsl_m + 20.0)


class ProbeChanges(TypedDict, total=False):
    """What a case changes on the default probe: its snapshot's fields, or the probe's own."""

    snap: SnapshotChanges
    params: dict[str, float]
    support: ReturnSupport
    rows: list[ParamRow]


CASES: list[tuple[str, ProbeChanges, ProbeChanges, list[str]]] = [
    # (step yaml, passing snapshot/probe changes, failing changes, words in the failure)
    ("  - gps: {min_fix: 3d, min_satellites: 8, max_hdop: 1.5}\n", {},
     {"snap": {"gps_fix_type": 2, "satellites": 5, "hdop": 3.0}},
     ["2D fix, needs 3D", "5 satellites, needs 8", "HDOP 3.00"]),
    ("  - gps: {min_fix: rtk}\n", {"snap": {"gps_fix_type": 6}}, {"snap": {"gps_fix_type": 4}},
     ["DGPS, needs RTK"]),
    ("  - home: {set: true, max_distance_m: 5}\n", {}, {"snap": {"home": None}},
     ["no home position"]),
    ("  - home: {max_distance_m: 5}\n", {}, {"snap": {"position": AIRBORNE}},
     ["150.0 m from the vehicle"]),
    ("  - battery: {min_percent: 80, min_voltage_v: 15}\n", {},
     {"snap": {"battery_percent": 20.0, "battery_voltage_v": 14.0}},
     ["battery 20 %, needs 80 %", "14.00 V"]),
    ("  - battery: {min_percent: 80}\n", {}, {"snap": {"battery_percent": None}},
     ["not reported"]),
    ("  - link: {max_heartbeat_age_s: 2, max_loss_percent: 10}\n", {},
     {"snap": {"heartbeat_age_s": 5.0, "link_loss_percent": 40.0}},
     ["5.0 s ago", "link loss 40 %"]),
    ("  - mode: [HOLD, POSCTL]\n", {}, {"snap": {"flight_mode": FlightMode.RETURN}},
     ["mode is RETURN, expected HOLD or POSCTL"]),
    ("  - armed: false\n", {}, {"snap": {"armed": True}}, ["armed, expected disarmed"]),
    ("  - return_altitude: {min_m: 25, max_m: 35}\n", {"snap": {"position": AIRBORNE}}, {},
     ["return altitude 0.0 m is below 25 m"]),
    ("  - return_altitude: {min_m: 25, from: [150, 0, 20]}\n", {},
     {"params": {"RTL_RETURN_ALT": 15.0}}, ["below 25 m"]),
    ("  - return_altitude: {max_m: 100}\n", {}, {"snap": {"home": None}},
     ["cannot plan the return", "home"]),
    ("  - return_available: {}\n", {},
     {"support": ReturnSupport(False, "no RTL", False, "no offboard")},
     ["Offboard is not available"]),
    ("  - return_available: {allow_fallback: false}\n", {},
     {"support": ReturnSupport(False, "no RTL", True, "PX4")}, ["requires the autopilot's own"]),
    ("  - params: p.yaml\n", {},
     {"rows": [ParamRow("RTL_RETURN_ALT", "40", "30", False)]},
     ["1 differ: RTL_RETURN_ALT 30 (profile 40)", "rtlctl set-params"]),
    ("  - wait: {until: {gps: {min_satellites: 8}}, timeout_s: 3}\n", {},
     {"snap": {"satellites": 4}}, ["still not after 3 s", "4 satellites"]),
]


def _probe(changes: ProbeChanges) -> FakeProbe:
    snap = snapshot(**changes.get("snap", {}))
    return FakeProbe(snap, params=changes.get("params"), support=changes.get("support"),
                     rows=changes.get("rows"))


@pytest.mark.parametrize(("steps", "good", "bad", "words"), CASES)
async def test_each_step_passes_and_fails(
    steps: str, good: ProbeChanges, bad: ProbeChanges, words: list[str],
    tmp_path: Path,
) -> None:
    ok = await run(tmp_path, steps, _probe(good))
    assert ok.passed, [r.message for r in ok.results]
    failed = await run(tmp_path, steps, _probe(bad))
    (result,) = failed.results
    assert result.status is Status.FAIL
    for w in words:
        assert w in result.message, result.message
    line = step_line(result)
    assert line.startswith("✘") and result.measured_text in line  # measured value ...
    assert f"[{result.expected_text}]" in line  # ... against the threshold


async def test_fallback_counts_as_available_with_a_warning(tmp_path: Path) -> None:
    probe = FakeProbe(support=ReturnSupport(False, "no RTL", True, "PX4 accepts Offboard"))
    report = await run(tmp_path, "  - return_available\n", probe)
    (r,) = report.results
    assert r.status is Status.WARN and report.passed
    assert "offboard fallback can fly it" in r.message
    assert step_line(r).startswith("! ") and r.message in step_line(r)


async def test_step_line_ends_every_name_with_two_spaces(tmp_path: Path) -> None:
    """examples/field-check.sh cuts a failed step's name at the first two spaces."""
    steps = "  - name: Battery before the long flight\n    battery: {min_percent: 99}\n"
    report = await run(tmp_path, steps + "  - armed: true\n", FakeProbe())
    lines = [step_line(r) for r in report.results]
    assert lines[0].startswith("✘  1. Battery before the long flight  95 %")
    assert lines[1].startswith("✘  2. armed               ")


async def test_return_altitude_is_plans_value(tmp_path: Path) -> None:
    probe = FakeProbe()
    report = await run(tmp_path, "  - return_altitude: {max_m: 500, from: [8, 0, 3]}\n", probe)
    (r,) = report.results
    expected = report_from_offset((8, 0, 3), probe.facts_, probe.params).plan.return_alt_m
    assert r.measured["return_altitude_m"] == pytest.approx(expected)
    assert r.measured["rule"] == "px4-1.16"


async def test_confirm(tmp_path: Path) -> None:
    step = '  - confirm: "Props clear?"\n'
    no_tty = await run(tmp_path, step, FakeProbe())
    assert no_tty.results[0].status is Status.FAIL
    assert "--yes" in no_tty.results[0].message
    yes = await run(tmp_path, step, FakeProbe(), assume_yes=True)
    assert yes.passed
    asked: list[str] = []

    async def answer_no(q: str) -> bool:
        asked.append(q)
        return False

    no = await run(tmp_path, step, FakeProbe(), ask=answer_no)
    assert asked == ["Props clear?"] and not no.passed


async def test_wait_seconds_and_until_later(tmp_path: Path) -> None:
    probe = FakeProbe(snapshot(satellites=4))
    clock = FakeClock()

    async def sleep(s: float) -> None:
        await clock.sleep(s)
        if clock.now >= 2.0:
            probe.snap = snapshot(satellites=11)

    cl = checklist(tmp_path, "  - wait: 1.5\n  - wait: {until: {gps: {min_satellites: 8}}, "
                             "timeout_s: 30, poll_s: 0.5}\n")
    report = await run_checklist(cl, probe, RunOptions(sleep=sleep, clock=clock))
    assert report.passed
    assert clock.slept[0] == 1.5
    assert report.results[1].measured["satellites"] == 11
    assert report.results[1].measured["waited_s"] == pytest.approx(0.5)


async def test_all_steps_run_unless_stop_on_fail(tmp_path: Path) -> None:
    steps = "  - armed: true\n  - battery: {min_percent: 10}\n  - gps\n"
    all_run = await run(tmp_path, steps, FakeProbe())
    assert [r.status for r in all_run.results] == [Status.FAIL, Status.PASS, Status.PASS]
    stopped = await run(tmp_path, steps, FakeProbe(), stop=True)
    assert [r.status for r in stopped.results] == [
        Status.FAIL, Status.SKIPPED, Status.SKIPPED]
    assert "step 1 failed" in stopped.results[1].message
    assert verdict_line(stopped).startswith("FAIL: T: 1 failed, 2 skipped of 3")


async def test_params_apply_only_when_asked(tmp_path: Path) -> None:
    rows = [ParamRow("RTL_RETURN_ALT", "40", "30", False)]
    probe = FakeProbe(rows=rows)
    await run(tmp_path, "  - params: p.yaml\n", probe)
    assert probe.applied == []  # a plain params step never writes
    probe = FakeProbe(rows=rows)
    report = await run(tmp_path, "  - params: {profile: p.yaml, apply: true}\n", probe)
    assert probe.applied == [tmp_path / "p.yaml"]
    assert report.passed and "applied" in report.results[0].message
    probe = FakeProbe(rows=rows, refuse_apply=True)
    report = await run(tmp_path, "  - params: {profile: p.yaml, apply: true}\n", probe)
    assert report.results[0].status is Status.FAIL
    assert "refused" in report.results[0].message


async def test_json_and_junit_documents(tmp_path: Path) -> None:
    steps = "  - gps\n  - name: Battery\n    battery: {min_percent: 99}\n  - return_available\n"
    report = await run(tmp_path, steps, FakeProbe(
        support=ReturnSupport(False, "x", True, "PX4")), stop=False)
    doc = json.loads(json.dumps(report.as_json()))
    assert doc["status"] == "fail" and doc["checklist"] == "T"
    assert doc["counts"] == {"pass": 1, "fail": 1, "warn": 1, "skipped": 0}
    assert [s["name"] for s in doc["steps"]] == ["gps", "Battery", "return_available"]
    for s in doc["steps"]:
        assert set(s) >= {"name", "status", "measured", "expected", "message", "line", "type"}
    assert doc["steps"][1]["measured"]["percent"] == 95.0
    assert doc["steps"][1]["expected"] == {"min_percent": 99}

    out = tmp_path / "r.xml"
    write_junit(out, report)
    suite = ET.parse(out).getroot()
    assert suite.tag == "testsuite" and suite.get("tests") == "3" and suite.get("failures") == "1"
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["01 gps", "02 Battery", "03 return_available"]
    failure = cases[1].find("failure")
    assert failure is not None and cases[0].find("failure") is None
    assert "95 %" in (failure.text or "")
    assert junit_xml(report).startswith('<?xml')
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".r.xml")] == []
    mask = os.umask(0)
    os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's 0600: others file it
