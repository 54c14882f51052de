"""Issue 9 §6: the connect listen ends on what was heard, not on a fixed heartbeat period.

The real MAVSDK against the sim at speedup 1 (PX4's 1 Hz HEARTBEAT, 10 Hz clock streams).
What is asserted is how the listen ended (on evidence, or the full period), never a duration
measured against a bound: the machines are noisy. The speed itself is bench/whole_process.py's.
"""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from rtlctl.base.selection import Selection
from rtlctl.vehicle import connect_fleet
from rtlctl.vehicle.fleet import SETTLE_S
from tests.conftest import SimFactory


async def _listen(url: str, selection: Selection | None = None) -> dict[str, Any]:
    async with connect_fleet(url, timeout_s=10, selection=selection) as fleet:
        vehicle = fleet.vehicles[0]
        hb = vehicle._telemetry.heartbeat
        return {"on_evidence": fleet.on_evidence, "listened_s": fleet.listened_s,
                "autopilot": None if hb is None else hb.autopilot, "sysids": fleet.sysids}


@pytest.mark.parametrize("autopilot, mav_autopilot", [("px4", 12), ("ardupilot", 3)])
def test_one_vehicle_is_chosen_with_its_heartbeat_asked_for(
    sim_factory: SimFactory, autopilot: str, mav_autopilot: int
) -> None:
    sim = sim_factory(speedup=1, autopilot=autopilot)
    mark = len(sim.log_lines())
    got = asyncio.run(_listen(sim.connect_url))
    assert got["sysids"] == (1,)
    assert got["autopilot"] == mav_autopilot  # known when the listen ended: it was asked for
    if autopilot == "px4":  # ArduPilot is found by its HEARTBEAT and streams once asked
        assert got["on_evidence"] and got["listened_s"] < SETTLE_S
    requests = [ln for ln in sim.log_lines()[mark:] if "MAV_CMD_REQUEST_MESSAGE" in ln]
    assert requests, "rtlctl asks for the HEARTBEAT instead of waiting for it"
    assert not [ln for ln in sim.log_lines()[mark:] if ln.startswith("param_set")]


def test_all_still_listens_a_whole_heartbeat_period(sim_factory: SimFactory) -> None:
    sim = sim_factory(speedup=1)
    got = asyncio.run(_listen(sim.connect_url, Selection.of(all_=True)))
    assert got["sysids"] == (1,)
    assert not got["on_evidence"] and got["listened_s"] >= SETTLE_S
