"""The checklist's `destination` step and the destination part of `return_available`
(issue 10 items 7 and 8), on the in-memory probe of test_check_runner."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtlctl.base.errors import UsageError
from rtlctl.base.waypoints import MavCmd, Mission, MissionItem, RallyPoint
from rtlctl.checklist import CheckReport, Status, StepResult
from rtlctl.checklist.model import DestinationStep
from rtlctl.core.destination import DestinationKind
from rtlctl.core.returnlogic import offset_deg
from tests.test_check_runner import HOME, FakeProbe, checklist, run


def rally(north_m: float, east_m: float, frame: int = 3) -> RallyPoint:
    lat, lon = offset_deg(HOME.lat_deg, HOME.lon_deg, north_m, east_m)
    return RallyPoint(lat, lon, 10.0, frame)


def landing(north_m: float, east_m: float) -> Mission:
    lat, lon = offset_deg(HOME.lat_deg, HOME.lon_deg, north_m, east_m)
    return Mission(
        (
            MissionItem(0, MavCmd.NAV_TAKEOFF, 3, HOME.lat_deg, HOME.lon_deg, 20.0),
            MissionItem(1, MavCmd.DO_LAND_START, 2),
            MissionItem(2, MavCmd.NAV_LAND, 3, lat, lon, 0.0),
        )
    )


def results(report: CheckReport) -> list[StepResult]:
    return list(report.results)


async def test_destination_from_where_the_survey_ends(tmp_path: Path) -> None:
    """ "From where the survey ends, this plane will return to the mission landing"."""
    probe = FakeProbe(mission=landing(0, 900))
    probe.params["RTL_TYPE"] = 1
    steps = "  - destination: {expect: mission_land, from: [600, 600, 60]}\n"
    report = await run(tmp_path, steps, probe)
    (res,) = results(report)
    assert res.status is Status.PASS, res
    assert "the mission landing" in res.message
    probe.params["RTL_TYPE"] = 0
    (res,) = results(await run(tmp_path, steps, probe))
    assert res.status is Status.FAIL
    assert "Return would go to home, not mission_land" in res.message


async def test_destination_rally_shorthand(tmp_path: Path) -> None:
    probe = FakeProbe(rally=[rally(140, 0)])
    (res,) = results(await run(tmp_path, "  - destination: rally\n", probe))
    assert res.status is Status.FAIL  # on home, home is closest
    (res,) = results(
        await run(tmp_path, "  - destination: {expect: rally, from: [150, 0, 20]}\n", probe)
    )
    assert res.status is Status.PASS, res


@pytest.mark.parametrize(
    "step", ["  - destination: {from: [150, 0, 20]}\n", "  - return_available\n"]
)
async def test_frame_6_rally_point_fails_both_steps(tmp_path: Path, step: str) -> None:
    probe = FakeProbe(rally=[rally(90, 0, frame=6)])
    (res,) = results(await run(tmp_path, step, probe))
    assert res.status is Status.FAIL
    assert "rally point 1 is stored in frame 6" in res.message
    assert "rtlctl rally set" in res.message


async def test_rtl_type_2_without_mission_fails(tmp_path: Path) -> None:
    probe = FakeProbe(mission=Mission(()))
    probe.params["RTL_TYPE"] = 2
    (res,) = results(await run(tmp_path, "  - destination\n", probe))
    assert res.status is Status.FAIL
    assert "RTL_TYPE 2 but no mission" in res.message


def test_loader_builds_the_step_and_rejects_bad_kinds(tmp_path: Path) -> None:
    cl = checklist(tmp_path, "  - destination: {expect: home, from: [10, 0, 5]}\n")
    (step,) = cl.steps
    assert isinstance(step, DestinationStep)
    assert step.expect is DestinationKind.HOME and step.start_offset == (10.0, 0.0, 5.0)
    with pytest.raises(UsageError, match="is not a destination; use one of home, rally"):
        checklist(tmp_path, "  - destination: {expect: airport}\n")
