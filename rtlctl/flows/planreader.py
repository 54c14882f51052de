"""The plan's parameters, read once and as late as the request allows (issue 17).

With --yes nothing the plan adds is read before the trigger: its parameters are read by name
once Return is on its way, the fallback's whole list only when the fallback flies. The plan
still starts from the snapshot in which Return was decided. Light on purpose: `return` loads it
before the trigger (rtlctl.flows.trigger), and what draws the plan after it
(rtlctl.flows.following).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import TYPE_CHECKING

from rtlctl.base.errors import RtlctlError
from rtlctl.flows.gather import StoredPlaces, read_plan_params
from rtlctl.flows.return_request import ReturnRequest
from rtlctl.flows.trigger import plan_report

if TYPE_CHECKING:
    from rtlctl.base.snapshot import Snapshot
    from rtlctl.core.planning import PlanReport, VehicleFacts
    from rtlctl.flows.terrain import TerrainCheck
    from rtlctl.vehicle import Vehicle, VehicleInfo


async def read_values(vehicle: Vehicle) -> dict[str, float]:
    """Every parameter as a number: the plan's and the fallback's (COM_RC_OVERRIDE,
    COM_OBL_RC_ACT, BAT_CRIT_THR...) in one list request; empty when the vehicle lists none."""
    try:
        params = await vehicle.get_all_params()
    except RtlctlError:
        return {}
    return {name: float(p.value) for name, p in params.items()}


async def read_plan_values(
    vehicle: Vehicle, info: VehicleInfo, timeout_s: float
) -> dict[str, float]:
    """The plan's parameters by name (one pipelined burst); empty when they cannot be read."""
    try:
        return await read_plan_params(vehicle, info, timeout_s, complete=False)
    except RtlctlError:
        return {}



class PlanReader:
    """The values and the plan report, read once: started by the trigger (`start`), or before
    it when --terrain or the question needs the plan."""

    def __init__(
        self, req: ReturnRequest, vehicle: Vehicle, info: VehicleInfo, snap: Snapshot,
        facts: VehicleFacts, stored: StoredPlaces, label: str,
    ) -> None:
        self.req, self.vehicle, self.info, self.snap = req, vehicle, info, snap
        self.facts, self.stored, self.label = facts, stored, label
        self.terrain: TerrainCheck | None = None
        self._values: asyncio.Task[dict[str, float]] | None = None

    def start(self) -> None:
        """Start the read (once); the trigger calls it as soon as Return is on its way."""
        if self._values is None:
            self._values = asyncio.create_task(
                read_plan_values(self.vehicle, self.info, self.req.timeout_s))

    async def gate_terrain(self, note: Callable[[str], None]) -> None:
        """--terrain: the gate needs the return altitude, so this one reads before sending."""
        if self.req.terrain is None:
            return
        from rtlctl.flows.terrain import terrain_gate

        _values, report = await self.planned()
        self.terrain = terrain_gate(report, self.req.terrain, self.req.terrain_margin_m,
                                    self.req.accept_terrain, note)

    async def planned(self, full: bool = False) -> tuple[dict[str, float], PlanReport]:
        """The values and the plan report; `full` adds the fallback's whole parameter list."""
        self.start()
        assert self._values is not None
        values = await self._values
        if full:
            values = {**values, **await read_values(self.vehicle)}
        return values, plan_report(self.snap, self.facts, values, self.req.rule, self.stored)

    def cancel(self) -> None:
        if self._values is not None and not self._values.done():
            self._values.cancel()
