"""`check CHECKLIST --all`: the same checklist on every selected vehicle at once.

Each vehicle gets its own probe and its own report; the checklist is GO only when every vehicle
passes. Questions (`confirm` steps) are asked one at a time, each naming its vehicle, so two
vehicles never talk over each other on the terminal.
"""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from rtlctl.base.fleetrun import VehicleOutcome, run_per_vehicle
from rtlctl.checklist.model import Checklist
from rtlctl.checklist.result import CheckReport
from rtlctl.checklist.runner import Ask, RunOptions, run_checklist

if TYPE_CHECKING:
    from rtlctl.vehicle import Vehicle

TELEMETRY_WARMUP_S = 3.0


async def run_checklist_fleet(
    checklist: Checklist,
    vehicles: Sequence[Vehicle],
    *,
    timeout_s: float,
    assume_yes: bool,
    ask: Ask | None,
    on_report: Callable[[int, CheckReport], None] | None = None,
) -> list[VehicleOutcome[CheckReport]]:
    """One report per vehicle (an RtlctlError instead where the vehicle could not be checked),
    in the vehicles' order; `on_report` sees each report as soon as its vehicle is done."""
    from rtlctl.core.autopilots import Command, describe, require
    from rtlctl.flows.gather import VehicleProbe

    ask_lock = asyncio.Lock()

    async def one(vehicle: Vehicle) -> CheckReport:
        async def ask_for_vehicle(question: str) -> bool:
            assert ask is not None
            async with ask_lock:
                return await ask(f"sysid {vehicle.sysid}: {question}")

        info = await vehicle.info()
        require(info, Command.CHECK)  # an autopilot rtlctl cannot check: that vehicle's exit 9
        await vehicle.wait_for_telemetry(timeout_s=min(timeout_s, TELEMETRY_WARMUP_S))
        options = RunOptions(
            assume_yes=assume_yes, ask=ask_for_vehicle if ask is not None else None
        )
        report = await run_checklist(checklist, VehicleProbe(vehicle, info, timeout_s), options)
        report = dataclasses.replace(
            report,
            vehicle={
                "sysid": vehicle.sysid,
                "type": info.vehicle_type,
                "autopilot": info.autopilot,
                "release": info.release,
                "label": describe(info),
            },
        )
        if on_report is not None:
            on_report(vehicle.sysid, report)
        return report

    return await run_per_vehicle(vehicles, one)


def fleet_passed(outcomes: Sequence[VehicleOutcome[CheckReport]]) -> bool:
    return all(o.value is not None and o.value.passed for o in outcomes)
