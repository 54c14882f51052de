"""`set-params --all`: the one-vehicle workflow on every selected vehicle at once.

Each vehicle runs `run_set_params` unchanged — validated, read, planned, uploaded, verified and
rolled back on its own — so one vehicle's refusal never touches another's parameters. The only
shared step is the confirmation: every vehicle plans first, then the crew answers once for all
of them (with the changes in front of them), then all uploads start together.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field, replace

from rtlctl.base.errors import RtlctlError, UsageError
from rtlctl.base.fleetrun import run_per_vehicle
from rtlctl.params.formats import read_profile
from rtlctl.params.session import (
    Context,
    SetRequest,
    collect_settings,
    precheck_offline,
    run_set_params,
)
from rtlctl.params.upload import Plan, UploadReport
from rtlctl.vehicle import Vehicle


@dataclass
class VehicleSet:
    """One vehicle's set-params: what it learnt, and its report or the error that stopped it."""

    sysid: int
    ctx: Context = field(default_factory=Context)
    report: UploadReport | None = None
    error: RtlctlError | None = None


PlannedChange = tuple[int, Plan, Context]  # sysid, its plan, its context (warnings)
ConfirmAll = Callable[[Sequence[PlannedChange]], Awaitable[bool]]


class _ConfirmOnce:
    """Holds every vehicle at its confirmation until all have planned (or stopped), then asks
    once. A vehicle with nothing to write never reaches the question; it just leaves."""

    def __init__(self, n_vehicles: int, confirm_all: ConfirmAll) -> None:
        self._waiting = n_vehicles
        self._confirm_all = confirm_all
        self._planned: list[PlannedChange] = []
        self._answer: asyncio.Future[bool] = asyncio.get_running_loop().create_future()
        self._task: asyncio.Task[None] | None = None

    async def confirm(self, sysid: int, plan: Plan, ctx: Context) -> bool:
        self._planned.append((sysid, plan, ctx))
        self._arrive()
        return await asyncio.shield(self._answer)

    def leave(self) -> None:
        self._arrive()

    def _arrive(self) -> None:
        self._waiting -= 1
        if self._waiting == 0 and self._task is None and self._planned:
            self._task = asyncio.ensure_future(self._ask())

    async def _ask(self) -> None:
        planned = sorted(self._planned, key=lambda p: p[0])
        try:
            answer = await self._confirm_all(planned)
        except BaseException as exc:
            self._answer.set_exception(exc)
            raise
        self._answer.set_result(answer)


def check_offline(req: SetRequest) -> None:
    """The checks that need no vehicle, once for the fleet before connecting (exit 2 at once,
    not once per vehicle); each vehicle's workflow repeats them, which costs nothing."""
    profile = read_profile(req.profile_path) if req.profile_path else None
    settings = collect_settings(req, profile, None)
    if not settings and req.rc_override is None:
        raise UsageError(
            "nothing to set: give a PROFILE file, a named option (e.g. --return-alt 40) or "
            "--set NAME=VALUE"
        )
    precheck_offline(settings)


async def run_set_params_fleet(
    req: SetRequest, vehicles: Sequence[Vehicle], confirm_all: ConfirmAll
) -> list[VehicleSet]:
    """Set-params on every vehicle concurrently; one result per vehicle, in their order."""
    gate = _ConfirmOnce(len(vehicles), confirm_all)
    results = {v.sysid: VehicleSet(v.sysid) for v in vehicles}

    async def one(vehicle: Vehicle) -> UploadReport:
        result = results[vehicle.sysid]
        confirmed = False

        async def confirm(plan: Plan, ctx: Context) -> bool:
            nonlocal confirmed
            confirmed = True
            return await gate.confirm(vehicle.sysid, plan, ctx)

        try:
            return await run_set_params(replace(req), result.ctx, confirm, vehicle=vehicle)
        finally:
            if not confirmed:
                gate.leave()

    for outcome in await run_per_vehicle(vehicles, one):
        results[outcome.sysid].report = outcome.value
        results[outcome.sysid].error = outcome.error
    return [results[v.sysid] for v in vehicles]
