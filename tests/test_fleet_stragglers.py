"""Issue 17 §6: `return --all --yes` chooses the fleet on evidence (as one vehicle is chosen)
instead of after a whole heartbeat period, and a vehicle first heard after that is sent Return
on its own, once it passes the same checks — or named with why not, the others unaffected.

Real MAVSDK, real UDP, two `rtlctl sim` processes sending to one udpin port: the second starts
only after the fleet was chosen, so it is a straggler by construction, not by timing. The late
window (SETTLE_S from the link's opening) is widened so that a slow start of the second sim on a
loaded machine still falls in it; the test stops listening once it has its straggler.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncGenerator
from typing import Any

import pytest

from rtlctl.base.errors import ExitCode
from rtlctl.base.selection import Selection
from rtlctl.flows.fleetwatch import VehicleResult, run_fleet, summary_lines
from rtlctl.flows.return_request import ReturnRequest
from rtlctl.vehicle import connect_fleet
from rtlctl.vehicle import fleet as fleet_module
from rtlctl.vehicle.fleet import Straggler
from tests.conftest import SimFactory, SimProcess, start_sim

pytestmark = pytest.mark.timeout(120)


async def _first(stragglers: AsyncGenerator[Straggler, None]) -> AsyncGenerator[Straggler, None]:
    """The first straggler, then no more (the widened window would otherwise run 60 s)."""
    async for straggler in stragglers:
        yield straggler
        return


async def _fleet_with_a_straggler(
    first: SimProcess, late_sim: dict[str, Any], started: list[SimProcess]
) -> tuple[tuple[int, ...], ExitCode, list[VehicleResult]]:
    selection = Selection.of(all_=True)
    async with connect_fleet(first.connect_url, 10, selection, step_aside=False,
                             stragglers=True) as fleet:
        chosen = fleet.sysids
        late = await asyncio.to_thread(start_sim, gcs_ports=[first.gcs_port], **late_sim)
        started.append(late)
        req = ReturnRequest(connect_url=first.connect_url, yes=True)
        code, results = await run_fleet(req, list(fleet), stragglers=_first(fleet.stragglers()))
    return chosen, code, results


def _run(first: SimProcess, late_sim: dict[str, Any]
         ) -> tuple[tuple[int, ...], ExitCode, list[VehicleResult], SimProcess]:
    started: list[SimProcess] = []
    try:
        chosen, code, results = asyncio.run(_fleet_with_a_straggler(first, late_sim, started))
    except BaseException:
        for sim in started:
            sim.stop()
        raise
    return chosen, code, results, started[0]


def test_a_vehicle_heard_after_the_choice_is_sent_return_too(
    sim_factory: SimFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fleet_module, "SETTLE_S", 60.0)
    first = sim_factory(speedup=1, start=(300, 0, 30))
    chosen, code, results, late = _run(first, {"speedup": 1, "start": (200, 0, 30), "sysid": 2})
    try:
        assert chosen == (1,)  # chosen on evidence: the second was not running yet
        by_id = {r.sysid: r for r in results}
        assert set(by_id) == {1, 2}
        assert by_id[1].code is ExitCode.OK and not by_id[1].late
        assert by_id[2].code is ExitCode.OK and by_id[2].late, by_id[2]
        assert code is ExitCode.OK
        late.wait_for(r"mode AUTO\.RTL", 15)
        first.wait_for(r"mode AUTO\.RTL", 15)
    finally:
        late.stop()


def test_a_straggler_that_cannot_return_is_named_and_the_others_fly(
    sim_factory: SimFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fleet_module, "SETTLE_S", 60.0)
    first = sim_factory(speedup=1, start=(300, 0, 30))
    chosen, code, results, late = _run(first, {"speedup": 1, "sysid": 2})  # on the ground
    try:
        assert chosen == (1,)
        by_id = {r.sysid: r for r in results}
        assert by_id[1].code is ExitCode.OK
        assert by_id[2].code is ExitCode.REFUSED and by_id[2].late
        assert "first heard after Return was sent to the others; not sent" in by_id[2].result
        assert "disarmed" in by_id[2].result
        assert code is ExitCode.REFUSED  # the fleet's code names the vehicle left on the ground
        assert any("sysid 2: exit 4" in line for line in summary_lines(results, code))
        first.wait_for(r"mode AUTO\.RTL", 15)
        assert not [ln for ln in late.log_lines() if "DO_SET_MODE" in ln]  # nothing sent to it
    finally:
        late.stop()


def test_without_stragglers_all_listens_the_whole_period(sim_factory: SimFactory) -> None:
    """`return --all` without --yes (a question) and every other --all command: everyone first."""
    sim = sim_factory(speedup=1)

    async def listen() -> tuple[bool, list[Straggler]]:
        async with connect_fleet(sim.connect_url, 10, Selection.of(all_=True)) as fleet:
            return fleet.on_evidence, [s async for s in fleet.stragglers()]

    on_evidence, stragglers = asyncio.run(listen())
    assert not on_evidence and stragglers == []
