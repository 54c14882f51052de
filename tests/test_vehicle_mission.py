"""rtlctl/vehicle/mission.py against the sim: rally points and the mission through MissionRaw,
checked on the sim's side (its store) and with a plain pymavlink download."""

from __future__ import annotations

import asyncio
import json

import pytest

from rtlctl.base.errors import LinkLostError, RefusedError
from rtlctl.base.waypoints import Frame, MavCmd, Mission, MissionItem, RallyPoint
from rtlctl.cli.runner import run_async
from rtlctl.vehicle import connect
from rtlctl.vehicle import mission as vm
from tests.conftest import SimFactory
from tests.mission_raw_gcs import RawGcs

pytestmark = pytest.mark.timeout(90)

POINTS = (
    RallyPoint(47.3987654, 8.5456789, 20.25, Frame.GLOBAL_RELATIVE_ALT),
    RallyPoint(47.3967, 8.5466, 512.5, Frame.GLOBAL),
)


def test_rally_round_trip_and_clear(sim_factory: SimFactory) -> None:
    sim = sim_factory()

    async def body() -> tuple[tuple[RallyPoint, ...], tuple[RallyPoint, ...]]:
        async with connect(sim.connect_url, 10) as v:
            assert await vm.download_rally_points(v) == ()
            await vm.upload_rally_points(v, POINTS)
            back = await vm.download_rally_points(v)
            stored = json.loads(sim.send("rally"))["rally"]
            assert [p["x"] for p in stored] == [473987654, 473967000]
            # the probe used after MAVSDK's TIMEOUT: PX4 re-acks the last item of a finished
            # upload, and answers ERROR for an item that belongs to no transfer
            assert await vm.probe_rally_upload_done(v, POINTS)
            assert not await vm.probe_rally_upload_done(v, POINTS[:1])
            await vm.clear_rally_points(v)
            return back, await vm.download_rally_points(v)

    back, after = run_async(body)
    assert [p.frame for p in back] == [3, 0]
    for got, sent in zip(back, POINTS, strict=True):
        assert got.lat_deg == pytest.approx(sent.lat_deg, abs=1e-7)
        assert got.lon_deg == pytest.approx(sent.lon_deg, abs=1e-7)
        assert got.alt_m == pytest.approx(sent.alt_m, abs=1e-3)
    assert after == ()


def test_frame6_point_is_read_as_frame6(sim_factory: SimFactory) -> None:
    sim = sim_factory()
    sim.send("rally 47.3987,8.5456,15,6")

    async def body() -> tuple[RallyPoint, ...]:
        async with connect(sim.connect_url, 10) as v:
            return await vm.download_rally_points(v)

    (p,) = run_async(body)
    assert p.frame == 6 and not p.return_safe


def test_mission_round_trip(sim_factory: SimFactory) -> None:
    sim = sim_factory()
    mission = Mission((
        MissionItem(0, MavCmd.NAV_TAKEOFF, Frame.GLOBAL_RELATIVE_ALT, 47.3977, 8.5456, 20.0),
        MissionItem(1, MavCmd.NAV_WAYPOINT, Frame.GLOBAL_RELATIVE_ALT, 47.3990, 8.5456, 30.0),
        MissionItem(2, MavCmd.DO_LAND_START, Frame.MISSION, 0.0, 0.0, 0.0),
        MissionItem(3, MavCmd.NAV_LAND, Frame.GLOBAL_RELATIVE_ALT, 47.3980, 8.5466, 0.0),
    ))

    async def body() -> tuple[Mission, Mission, Mission]:
        async with connect(sim.connect_url, 10) as v:
            empty = await vm.download_mission(v)
            await vm.upload_mission(v, mission)
            got = await vm.download_mission(v)
            await vm.clear_mission(v)
            return empty, got, await vm.download_mission(v)

    empty, got, cleared = run_async(body)
    assert empty.items == () and cleared.items == ()
    assert [i.command for i in got.items] == [22, 16, 189, 21]
    assert got.land_start_index() == 2 and got.land_index() == 3
    with RawGcs(sim.gcs_port) as gcs:
        assert gcs.download(0) == []


def test_refused_and_link_lost(sim_factory: SimFactory) -> None:
    sim = sim_factory()

    async def body() -> None:
        async with connect(sim.connect_url, 10) as v:
            sim.send("refuse-next-mission DENIED")
            with pytest.raises(RefusedError) as refused:
                await vm.upload_rally_points(v, POINTS)
            assert "DENIED" in refused.value.message
            sim.send("cut-link 30")
            with pytest.raises(LinkLostError):
                await vm.with_deadline(vm.download_rally_points(v), 20, "reading")

    run_async(body)
    assert json.loads(sim.send("rally")) == {"rally": []}


def test_deadline_is_link_lost() -> None:
    async def slow() -> None:
        await asyncio.sleep(5)

    with pytest.raises(LinkLostError):
        run_async(lambda: vm.with_deadline(slow(), 0.05, "x"))
