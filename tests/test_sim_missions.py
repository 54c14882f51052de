"""The sim's mission protocol, over plain pymavlink and over MAVSDK's MissionRaw.

What matters: items are stored exactly as sent (frame 6 stays 6), types 0 and 2 are separate,
clear works, a partial upload is re-requested and then abandoned with the previous list kept,
and the fault hooks refuse / corrupt as documented.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

import pytest
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.plugins.mission_raw import MissionItem as MavsdkItem
from mavsdk.plugins.mission_raw import MissionRawError
from pymavlink.dialects.v20 import common as M

from tests.conftest import SimFactory, SimProcess
from tests.mavsdk_client import mavsdk_client
from tests.mission_raw_gcs import RawGcs, RawItem, rally_item

pytestmark = pytest.mark.timeout(90)

RALLY = 2
MISSION = 0


def _sim_rally(sim: SimProcess) -> list[dict[str, Any]]:
    return list(json.loads(sim.send("rally"))["rally"])


def _mission_items() -> list[RawItem]:
    return [
        RawItem(3, 22, 473977420, 85455940, 20.0),
        RawItem(3, 16, 473987420, 85455940, 30.0, (0.0, 2.0, 0.0, float("nan"))),
        RawItem(2, 189, 0, 0, 0.0),
        RawItem(3, 21, 473977420, 85465940, 0.0),
    ]


def test_raw_rally_upload_download_keeps_frames(sim_factory: SimFactory) -> None:
    sim = sim_factory()
    items = [rally_item(47.3987, 8.5456, 20.0, 3), rally_item(47.3967, 8.5466, 512.5, 0),
             rally_item(47.3977, 8.5476, 15.0, 6)]
    with RawGcs(sim.gcs_port) as gcs:
        assert gcs.upload(items, RALLY) == M.MAV_MISSION_ACCEPTED
        back = gcs.download(RALLY)
        assert [(i.frame, i.command, i.x, i.y, i.z) for i in back] == [
            (i.frame, i.command, i.x, i.y, i.z) for i in items]
        assert gcs.download(MISSION) == []  # the mission list is separate
    stored = _sim_rally(sim)
    assert [p["frame"] for p in stored] == [3, 0, 6]
    assert stored[1]["alt_m"] == pytest.approx(512.5)
    sim.wait_for(r"^mission_upload rally 3 -> ACCEPTED")


def test_raw_mission_upload_download_clear(sim_factory: SimFactory) -> None:
    sim = sim_factory()
    items = _mission_items()
    with RawGcs(sim.gcs_port) as gcs:
        assert gcs.upload(items, MISSION) == M.MAV_MISSION_ACCEPTED
        assert gcs.upload([rally_item(47.0, 8.0, 10.0, 3)], RALLY) == M.MAV_MISSION_ACCEPTED
        back = gcs.download(MISSION)
        assert [(i.frame, i.command, i.x, i.y) for i in back] == [
            (i.frame, i.command, i.x, i.y) for i in items]
        assert back[1].params[1] == 2.0
        assert gcs.clear(MISSION) == M.MAV_MISSION_ACCEPTED
        assert gcs.download(MISSION) == []
        assert len(gcs.download(RALLY)) == 1  # clearing the mission left the rally points
        assert gcs.upload([], RALLY) == M.MAV_MISSION_ACCEPTED  # count 0 clears too
        assert gcs.download(RALLY) == []
    sim.wait_for(r"^mission_clear mission -> ACCEPTED")


def test_partial_upload_is_re_requested_then_abandoned(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory()
    sim.send("rally 47.1,8.1,30,3")
    with RawGcs(sim.gcs_port) as gcs:
        gcs.send(M.MAVLink_mission_count_message(gcs.target, 1, 3, RALLY))
        req = gcs.recv(["MISSION_REQUEST_INT"], 5.0)
        assert req is not None and req.seq == 0 and req.mission_type == RALLY
        it = rally_item(47.2, 8.2, 40.0, 3)
        gcs.send(M.MAVLink_mission_item_int_message(
            gcs.target, 1, 0, it.frame, it.command, 0, 1, 0, 0, 0, 0, it.x, it.y, it.z, RALLY))
        seen = 0
        while seen < 2:  # PX4 re-requests the awaited item every 500 ms of silence
            req = gcs.recv(["MISSION_REQUEST_INT"], 5.0)
            assert req is not None, "the sim never re-requested item 1"
            if req.seq == 1:
                seen += 1
        sim.wait_for(r"^mission_upload rally timeout after 1/3 items, previous rally kept", 15)
        assert [round(p["lat_deg"], 4) for p in _sim_rally(sim)] == [47.1]
        # and the next transfer is served normally
        assert gcs.upload([it], RALLY) == M.MAV_MISSION_ACCEPTED
    assert [round(p["lat_deg"], 4) for p in _sim_rally(sim)] == [47.2]


def test_too_many_points_no_space_and_refuse_hook(sim_factory: SimFactory) -> None:
    sim = sim_factory()
    with RawGcs(sim.gcs_port) as gcs:
        many = [rally_item(47.0 + i * 1e-3, 8.0, 10.0, 3) for i in range(33)]
        assert gcs.upload(many, RALLY) == M.MAV_MISSION_NO_SPACE
        assert gcs.upload(many[:2], RALLY) == M.MAV_MISSION_ACCEPTED
        assert sim.send("refuse-next-mission DENIED") == "ok refuse-next-mission DENIED"
        assert gcs.upload(many[2:5], RALLY) == M.MAV_MISSION_DENIED
        assert len(gcs.download(RALLY)) == 2  # refused: the previous list is kept
        assert sim.send("corrupt-next-mission") == "ok corrupt-next-mission"
        assert gcs.upload(many[2:5], RALLY) == M.MAV_MISSION_ACCEPTED
        back = gcs.download(RALLY)
        assert back[-1].x != many[4].x  # stored a different value than sent
        assert back[0].x == many[2].x


def test_control_hooks_seed_and_clear(sim_factory: SimFactory) -> None:
    sim = sim_factory()
    reply = json.loads(sim.send("rally 47.39,8.54,20,3;47.40,8.55,500,0"))
    assert [p["frame"] for p in reply["rally"]] == [3, 0]
    reply = json.loads(sim.send("mission 189,2,0,0,0;21,3,47.4,8.55,0"))
    assert [i["command"] for i in reply["mission"]] == [189, 21]
    assert sim.send("rally 47.39,8.54").startswith("error")
    assert sim.send("mission-clear") == "ok mission-clear"
    assert sim.send("rally-clear") == "ok rally-clear"
    assert json.loads(sim.send("rally")) == {"rally": []}
    assert json.loads(sim.send("mission")) == {"mission": []}


def _mavsdk_rally(lat: float, lon: float, alt: float, frame: int, seq: int) -> MavsdkItem:
    return MavsdkItem(seq=seq, frame=frame, command=5100, current=0, autocontinue=1,
                      x=round(lat * 1e7), y=round(lon * 1e7), z=alt, mission_type=RALLY)


def test_mavsdk_mission_raw_against_the_sim(sim_factory: SimFactory) -> None:
    sim = sim_factory()

    async def body() -> None:
        async with mavsdk_client(sim.connect_url) as c:
            mr = MissionRawAsync(c.system)
            try:
                pts = [_mavsdk_rally(47.3987, 8.5456, 20.0, 3, 0),
                       _mavsdk_rally(47.3967, 8.5466, 510.0, 0, 1)]
                await mr.upload_rally_points(pts)
                back = await mr.download_rallypoints()
                assert [(i.frame, i.x, i.y, round(i.z, 3)) for i in back] == [
                    (3, 473987000, 85456000, 20.0), (0, 473967000, 85466000, 510.0)]
                mission = [MavsdkItem(seq=i, frame=it.frame, command=it.command,
                                      current=int(i == 0),  # MAVSDK: exactly one current
                                      autocontinue=1, x=it.x, y=it.y, z=it.z, mission_type=0)
                           for i, it in enumerate(_mission_items())]
                await mr.upload_mission(mission)
                got = await mr.download_mission()
                assert [i.command for i in got] == [22, 16, 189, 21]
                await mr.clear_mission()
                assert await mr.download_mission() == []
                assert len(await mr.download_rallypoints()) == 2
                sim.send("refuse-next-mission DENIED")
                with pytest.raises(MissionRawError) as err:
                    await mr.upload_rally_points(pts[:1])
                assert err.value.result.name == "DENIED"
                assert len(await mr.download_rallypoints()) == 2
            finally:
                mr.destroy()

    asyncio.run(body())
    assert [p["frame"] for p in _sim_rally(sim)] == [3, 0]


def test_stale_upload_refuses_counts_until_cancelled(
    sim_factory: SimFactory,
) -> None:
    """PX4 answers a new MISSION_COUNT during a half-done upload with ERROR (and keeps waiting);
    MISSION_ACK OPERATION_CANCELLED from the same partner ends it at once."""
    sim = sim_factory()
    items = [rally_item(47.2, 8.2, 40.0, 3), rally_item(47.3, 8.3, 40.0, 3)]
    with RawGcs(sim.gcs_port) as gcs:
        gcs.send(M.MAVLink_mission_count_message(gcs.target, 1, 2, RALLY))
        assert gcs.recv(["MISSION_REQUEST_INT"], 5.0) is not None
        it = items[0]
        gcs.send(M.MAVLink_mission_item_int_message(
            gcs.target, 1, 0, it.frame, it.command, 0, 1, 0, 0, 0, 0, it.x, it.y, it.z, RALLY))
        req = gcs.recv(["MISSION_REQUEST_INT"], 5.0)
        assert req is not None and req.seq == 1  # the sim now waits for item 1, never sent
        gcs.send(M.MAVLink_mission_count_message(gcs.target, 1, 2, RALLY))
        ack = gcs.recv(["MISSION_ACK"], 5.0)
        assert ack is not None and ack.type == M.MAV_MISSION_ERROR  # busy: a new upload refused
        gcs.send(M.MAVLink_mission_ack_message(gcs.target, 1,
                                               M.MAV_MISSION_OPERATION_CANCELLED, RALLY))
        sim.wait_for(r"^mission_upload rally cancelled by the GCS", 60)
        assert gcs.upload(items, RALLY) == M.MAV_MISSION_ACCEPTED
    assert len(_sim_rally(sim)) == 2
