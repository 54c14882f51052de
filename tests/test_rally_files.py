"""Rally files, checks and the all-or-nothing logic, without a vehicle: unit and property tests."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Sequence
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.errors import ExitCode, LinkLostError, RefusedError, UsageError
from rtlctl.base.waypoints import Frame, RallyPoint
from rtlctl.rally.files import (
    load_mission,
    plan_json,
    rally_yaml,
    read_rally_file,
)
from rtlctl.rally.upload import Result, execute
from rtlctl.rally.validate import load_rally_points, mismatch, point_warnings, resolve_points
from rtlctl.vehicle import VehicleInfo
from rtlctl.vehicle.mission import MissionRefusedError

HOME = (47.397742, 8.545594, 488.0)

lat = st.floats(-89.9, 89.9, allow_nan=False)
lon = st.floats(-179.9, 179.9, allow_nan=False)
alt = st.floats(-400, 9000, allow_nan=False)
frame = st.sampled_from([Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT])
points_st = st.lists(st.builds(lambda a, b, c, f: RallyPoint(round(a, 7), round(b, 7),
                                                             round(c, 2), int(f)),
                               lat, lon, alt, frame), min_size=1, max_size=32)


@settings(max_examples=60, deadline=None)
@given(points_st)
def test_yaml_round_trip_property(tmp_path_factory: pytest.TempPathFactory,
                                  points: list[RallyPoint]) -> None:
    path = tmp_path_factory.mktemp("y") / "r.yaml"
    path.write_text(rally_yaml(points, HOME))
    back = load_rally_points(str(path), None)
    assert mismatch(points, back) is None


@settings(max_examples=60, deadline=None)
@given(points_st)
def test_plan_round_trip_property(tmp_path_factory: pytest.TempPathFactory,
                                  points: list[RallyPoint]) -> None:
    path = tmp_path_factory.mktemp("p") / "r.plan"
    path.write_text(plan_json(points, HOME))
    back = load_rally_points(str(path), HOME)
    assert all(p.frame == Frame.GLOBAL_RELATIVE_ALT for p in back)  # QGC: above home
    for a, b in zip(points, back, strict=True):
        assert b.alt_amsl_m(HOME[2]) == pytest.approx(a.alt_amsl_m(HOME[2]), abs=0.011)
        assert abs(a.lat_deg - b.lat_deg) <= 1e-7 and abs(a.lon_deg - b.lon_deg) <= 1e-7


@settings(max_examples=100, deadline=None)
@given(points_st, st.integers(0, 31), st.sampled_from(["lat", "alt", "frame"]))
def test_mismatch_sees_every_change(points: list[RallyPoint], k: int, what: str) -> None:
    i = k % len(points)
    p = points[i]
    changed = {"lat": RallyPoint(p.lat_deg + 3e-7, p.lon_deg, p.alt_m, p.frame),
               "alt": RallyPoint(p.lat_deg, p.lon_deg, p.alt_m + 0.02, p.frame),
               "frame": RallyPoint(p.lat_deg, p.lon_deg, p.alt_m, 6)}[what]
    other = [*points[:i], changed, *points[i + 1:]]
    assert mismatch(points, other) is not None
    assert mismatch(points, points[:-1]) is not None
    assert mismatch(points, list(points)) is None


def test_local_points_resolve_against_home(tmp_path: Path) -> None:
    f = tmp_path / "r.yaml"
    f.write_text("points:\n  - {north_m: 100, east_m: -50, up_m: 30}\n")
    (p,) = load_rally_points(str(f), HOME)
    assert p.frame == Frame.GLOBAL_RELATIVE_ALT and p.alt_m == 30
    assert p.lat_deg > HOME[0] and p.lon_deg < HOME[1]
    with pytest.raises(UsageError, match="no home position"):
        load_rally_points(str(f), None)


@pytest.mark.parametrize("text, match", [
    ("points:\n  - {lat_deg: 47, lon_deg: 8, alt_m: 3, north_m: 1}\n", "mixes"),
    ("points:\n  - {lat_deg: 47, lon_deg: 8}\n", "missing alt_m"),
    ("points:\n  - {lat_deg: 47, lon_deg: 8, alt_m: 3, speed: 1}\n", "unknown key"),
    ("points:\n  - {lat_deg: true, lon_deg: 8, alt_m: 3}\n", "not a number"),
    ("points:\n  - {lat_deg: 47, lon_deg: 8, alt_m: 30000}\n", "beyond"),
    ("points:\n  - {lat_deg: 47, lon_deg: 8, alt_m: 3, frame: 10}\n", "unknown frame"),
    ("format: rtlctl-profile/1\nparams: {}\n", "format"),
    ("params:\n  RTL_RETURN_ALT: 40\n", "no 'points:'"),
    ("- 1\n- 2\n", "mapping"),
])
def test_bad_yaml_values(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "r.yaml"
    f.write_text(text)
    with pytest.raises(UsageError, match=match):
        load_rally_points(str(f), HOME)


def test_error_names_point_and_line(tmp_path: Path) -> None:
    f = tmp_path / "r.yaml"
    f.write_text("points:\n  - {lat_deg: 47, lon_deg: 8, alt_m: 3}\n"
                 "  - {lat_deg: 95, lon_deg: 8, alt_m: 3}\n")
    with pytest.raises(UsageError) as err:
        load_rally_points(str(f), HOME)
    assert "r.yaml point 2 (line 3)" in err.value.message


def test_warnings_near_home_and_far() -> None:
    near = RallyPoint(HOME[0] + 2e-5, HOME[1], 10, 3)
    far = RallyPoint(HOME[0] + 1.0, HOME[1], 10, 3)
    warns = point_warnings([near, far], HOME, (1, 16))
    assert any("ignores rally points within 10 m" in w for w in warns)
    assert any("km from home" in w for w in warns)
    assert not any("ignores" in w for w in point_warnings([near], HOME, (1, 11)))


def test_frame_numbers_map_to_0_and_3(tmp_path: Path) -> None:
    f = tmp_path / "r.yaml"
    f.write_text("points:\n  - {lat_deg: 47, lon_deg: 8, alt_m: 3, frame: 6}\n"
                 "  - {lat_deg: 47, lon_deg: 8, alt_m: 300, frame: 5}\n")
    resolved = resolve_points(read_rally_file(str(f)).specs, None)
    assert [p.frame for p in resolved.points] == [3, 0]
    assert len(resolved.notes) == 2


def test_load_mission_from_plan(tmp_path: Path) -> None:
    plan = {"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 22, "frame": 3, "params": [0, 0, 0, None, 47.1, 8.1,
                                                                     20]},
        {"type": "SimpleItem", "command": 189, "frame": 2, "params": [0] * 7},
        {"type": "ComplexItem", "complexItemType": "survey", "TransectStyleComplexItem": {
            "Items": [{"type": "SimpleItem", "command": 16, "frame": 3,
                       "params": [0, 0, 0, 0, 47.2, 8.2, 30]}]}},
        {"type": "SimpleItem", "command": 21, "frame": 3, "params": [0, 0, 0, 0, 47.3, 8.3, 0]},
    ], "plannedHomePosition": [47, 8, 400]}}
    f = tmp_path / "m.plan"
    f.write_text(json.dumps(plan))
    m = load_mission(str(f))
    assert [i.command for i in m.items] == [22, 189, 16, 21]
    assert [i.seq for i in m.items] == [0, 1, 2, 3]
    assert m.land_start_index() == 1 and m.land_index() == 3
    assert m.items[2].lat_deg == 47.2
    y = tmp_path / "m.yaml"
    y.write_text("mission:\n  - {command: DO_LAND_START, frame: 2}\n"
                 "  - {command: NAV_LAND, lat_deg: 47.3, lon_deg: 8.3, alt_m: 0}\n")
    assert load_mission(str(y)).has_landing
    with pytest.raises(UsageError):
        load_mission(str(tmp_path / "missing.plan"))


# ---------------------------------------------------------------- the upload logic, scripted


class FakeIO:
    """A vehicle list with scripted failures: `fail_uploads` raise in order, `corrupt` changes
    what is stored on the next successful upload."""

    def __init__(self, stored: Sequence[RallyPoint]) -> None:
        self.stored = tuple(stored)
        self.fail_uploads: list[Exception] = []
        self.fail_downloads: list[Exception] = []
        self.corrupt = 0
        self.drop = 0  # uploads that "succeed" but never reach the store
        self.uploads = 0

    async def download(self) -> tuple[RallyPoint, ...]:
        if self.fail_downloads:
            raise self.fail_downloads.pop(0)
        return self.stored

    async def upload(self, points: Sequence[RallyPoint]) -> None:
        self.uploads += 1
        if self.fail_uploads:
            raise self.fail_uploads.pop(0)
        if self.drop:
            self.drop -= 1
            return
        pts = list(points)
        if self.corrupt and pts:
            self.corrupt -= 1
            p = pts[-1]
            pts[-1] = RallyPoint(p.lat_deg + 1e-4, p.lon_deg, p.alt_m, p.frame)
        self.stored = tuple(pts)


OLD = (RallyPoint(47.1, 8.1, 30, 3),)
NEW = (RallyPoint(47.2, 8.2, 40, 3), RallyPoint(47.3, 8.3, 500, 0))


def _run(io: FakeIO) -> Result:
    return asyncio.run(execute(io, NEW, OLD)).result


def test_execute_applied_and_rolled_back() -> None:
    io = FakeIO(OLD)
    assert _run(io) is Result.APPLIED and io.stored == NEW
    io = FakeIO(OLD)
    io.corrupt = 1
    report = asyncio.run(execute(io, NEW, OLD))
    assert report.result is Result.ROLLED_BACK and report.exit_code == ExitCode.REFUSED
    assert io.stored == OLD


def test_execute_restore_failing_is_reported() -> None:
    io = FakeIO(OLD)
    io.corrupt = 2  # the restore reads back wrong too
    assert _run(io) is Result.ROLLBACK_INCOMPLETE

    class RestoreLost(FakeIO):
        async def upload(self, points: Sequence[RallyPoint]) -> None:
            if points == OLD:
                raise LinkLostError("gone")
            await super().upload(points)

    io = RestoreLost(OLD)
    io.corrupt = 1
    io.fail_uploads = []
    io.fail_downloads = []

    async def restore_lost() -> Result:
        return (await execute(io, NEW, OLD)).result

    assert asyncio.run(restore_lost()) is Result.ROLLBACK_INCOMPLETE


def test_execute_refused_and_link_lost() -> None:
    io = FakeIO(OLD)
    io.fail_uploads = [MissionRefusedError("writing: refused (DENIED)", "DENIED")]
    assert _run(io) is Result.REFUSED and io.uploads == 1
    io = FakeIO(OLD)
    io.fail_uploads = [LinkLostError("no answer")]
    report = asyncio.run(execute(io, NEW, OLD))
    assert report.result is Result.LINK_LOST and report.exit_code == ExitCode.LINK_LOST
    assert report.final is None
    io = FakeIO(OLD)
    io.fail_downloads = [LinkLostError("no answer")]
    assert _run(io) is Result.LINK_LOST


def test_busy_is_retried_denied_is_not() -> None:
    io = FakeIO(OLD)
    io.fail_uploads = [MissionRefusedError("busy", "ERROR")]
    assert _run(io) is Result.APPLIED and io.uploads == 2
    io = FakeIO(OLD)
    io.fail_uploads = [RefusedError("no")]
    assert _run(io) is Result.REFUSED


def test_an_upload_that_never_took_effect_is_sent_again() -> None:
    io = FakeIO(OLD)
    io.drop = 1  # acked, but the vehicle still has exactly its previous list
    assert _run(io) is Result.APPLIED and io.uploads == 2 and io.stored == NEW
    io = FakeIO(OLD)
    io.drop = 2  # twice: give up, nothing changed on the vehicle
    report = asyncio.run(execute(io, NEW, OLD))
    assert report.result is Result.ROLLED_BACK and io.stored == OLD


def _px4_info(release: str | None) -> VehicleInfo:
    return VehicleInfo(vehicle_type="mc", autopilot="PX4", flight_sw_version=None,
                       release=release, sysid=1, mav_type=2)


@pytest.mark.parametrize(("release", "frame", "safe"), [
    ("1.16.0", Frame.GLOBAL_RELATIVE_ALT_INT, False),  # 1.16 cannot read a frame-6 point
    ("1.18.0", Frame.GLOBAL_RELATIVE_ALT_INT, True),   # PX4 main stores frame 3 as 6 and flies it
    ("1.18.0", Frame.GLOBAL_RELATIVE_ALT, True),
    (None, Frame.GLOBAL_RELATIVE_ALT_INT, False),      # release unknown: the worst case
])
def test_rally_get_json_return_safe_follows_the_release(
        release: str | None, frame: int, safe: bool) -> None:
    """`rally get --json` on PX4 main must not call the frame-6 point it stored unusable."""
    from rtlctl.cli.rally import point_json

    point = RallyPoint(47.3979, 8.5461, 30.0, frame)
    assert point_json(1, point, None, _px4_info(release))["return_safe"] is safe
    assert point_json(1, point, None)["return_safe"] is point.return_safe  # no vehicle: as stored
