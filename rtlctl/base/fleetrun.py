"""One workflow, run on every selected vehicle at once, each result kept apart.

Concurrency is plain asyncio on the fleet's one loop: a vehicle's workflow waits on its own
vehicle only, so twenty uploads cost about one. A workflow's RtlctlError is that vehicle's
result, never the whole command's; the command's exit code is the most serious one among them.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

from rtlctl.base.errors import ExitCode, RtlctlError

T = TypeVar("T")
V = TypeVar("V", bound="HasSysid")

# Worst first: what leaves the most unknown about a vehicle outranks a clean refusal.
SEVERITY: tuple[ExitCode, ...] = (
    ExitCode.TERMINATED,
    ExitCode.HANGUP,
    ExitCode.INTERRUPTED,
    ExitCode.LINK_LOST,
    ExitCode.MODE_CHANGED,
    ExitCode.PILOT_TOOK_OVER,
    ExitCode.TIMEOUT,
    ExitCode.REFUSED,
    ExitCode.UNSUPPORTED,
    ExitCode.NO_VEHICLE,
    ExitCode.SIGNING,
    ExitCode.USAGE,
    ExitCode.OUTPUT_ERROR,
    ExitCode.RECORD_INCOMPLETE,
    ExitCode.DIFFERS,
    ExitCode.OK,
)


class HasSysid(Protocol):
    @property
    def sysid(self) -> int: ...


@dataclass(frozen=True)
class VehicleOutcome(Generic[T]):
    sysid: int
    value: T | None  # the workflow's result, None when it raised
    error: RtlctlError | None

    @property
    def exit_code(self) -> ExitCode:
        return self.error.exit_code if self.error is not None else ExitCode.OK


def most_serious(codes: Iterable[ExitCode | int]) -> ExitCode:
    """The exit code of a fleet command: the worst per-vehicle code (OK when there is none)."""
    found = {ExitCode(int(c)) for c in codes}
    for code in SEVERITY:
        if code in found:
            return code
    unranked = found - {ExitCode.OK}  # a code added later and not ranked yet: never lost
    return max(unranked) if unranked else ExitCode.OK


async def run_per_vehicle(
    vehicles: Sequence[V], workflow: Callable[[V], Awaitable[T]]
) -> list[VehicleOutcome[T]]:
    """`workflow(vehicle)` for every vehicle concurrently; outcomes in the vehicles' order."""

    async def one(vehicle: V) -> VehicleOutcome[T]:
        try:
            return VehicleOutcome(vehicle.sysid, await workflow(vehicle), None)
        except RtlctlError as exc:
            return VehicleOutcome(vehicle.sysid, None, exc)

    return list(await asyncio.gather(*(one(v) for v in vehicles)))
