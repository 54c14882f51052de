"""Helpers for the fallback's flight tests: fly OffboardReturn against `rtlctl sim --no-rtl`,
record the sim's own `state` (sim time, position, mode) while it flies, compare profiles."""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from rtlctl.core.returnlogic import Plan, Rule
from rtlctl.fallback import OffboardReturn, params_source
from rtlctl.fallback.executor import FallbackResult
from rtlctl.flows.gather import facts_from_info
from rtlctl.flows.planreader import read_values
from rtlctl.flows.trigger import plan_report
from rtlctl.vehicle import ParamType, Vehicle, connect
from tests.conftest import SimProcess, until_snapshot


@dataclass
class Recorder:
    """Samples the sim's `state` from a thread (the sim's clock, not ours)."""

    sim: SimProcess
    period_s: float = 0.05
    samples: list[dict[str, Any]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> None:
        def run() -> None:
            while not self._stop.is_set():
                try:
                    self.samples.append(self.sim.state())
                except Exception:
                    return
                time.sleep(self.period_s)

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)

    def between(self, first: int = 0) -> list[dict[str, Any]]:
        return self.samples[first:]


@dataclass(frozen=True)
class Profile:
    peak_alt_m: float
    path_length_m: float
    duration_s: float
    cruise_alts_m: tuple[float, ...]
    final: dict[str, Any]


def profile_of(samples: list[dict[str, Any]], active: str) -> Profile:
    """Profile from the first sample in an `active` mode (OFFBOARD / AUTO.RTL / AUTO.LAND) to
    touchdown (or the last active sample)."""
    modes = active.split("|")
    keep: list[dict[str, Any]] = []
    for s in samples:
        if not keep and s["mode"] not in modes:
            continue
        if keep and s["mode"] not in modes and not s["landed"]:
            break
        keep.append(s)
        if s["landed"]:
            break
    assert keep, f"no samples in {active}"
    path = 0.0
    for a, b in itertools.pairwise(keep):
        path += math.dist((a["n"], a["e"], a["up"]), (b["n"], b["e"], b["up"]))
    return Profile(
        peak_alt_m=max(s["up"] for s in keep),
        path_length_m=path,
        duration_s=keep[-1]["sim_time"] - keep[0]["sim_time"],
        cruise_alts_m=tuple(s["up"] for s in keep),
        final=keep[-1],
    )


async def set_params(vehicle: Vehicle, params: Mapping[str, tuple[float, ParamType]]) -> None:
    for name, (value, ptype) in params.items():
        await vehicle.set_param(name, value, ptype)


@dataclass(frozen=True)
class FallbackSetup:
    """What `rtlctl return` hands the fallback: its plan, the parameters read, their source."""

    plan: Plan
    values: dict[str, float]
    source: str

    def fly(self, vehicle: Vehicle, **kwargs: Any) -> OffboardReturn:
        snap = vehicle.snapshot()
        assert snap.position is not None and snap.home is not None
        return OffboardReturn(
            vehicle,
            self.plan,
            vehicle_params=self.values,
            home=snap.home,
            start=snap.position,
            params_source=self.source,
            **kwargs,
        )


async def plan_here(vehicle: Vehicle, rule: Rule | None) -> FallbackSetup:
    """The fallback's plan through the product's own path (`returning.plan_report`, i.e.
    `planning.build_report`) from the vehicle's state and parameters right now."""
    snap = vehicle.snapshot()
    assert snap.position is not None and snap.home is not None
    info = await vehicle.info()
    values = await read_values(vehicle)
    report = plan_report(snap, facts_from_info(info, snap), values, rule)
    plan = report.fallback_plan
    return FallbackSetup(plan, values, params_source(values, plan.rule))


async def ready(vehicle: Vehicle, timeout_s: float = 10.0) -> None:
    await until_snapshot(
        vehicle,
        lambda s: (s.position is not None and s.home is not None and s.in_air and s.armed
                   and s.gps_fix_type >= 3),
        timeout_s,
        "the vehicle ready (flying, position, home, 3D fix)",
    )


async def fly_fallback(
    url: str,
    *,
    rule: Rule = Rule.SEED,
    params: Mapping[str, tuple[float, ParamType]] | None = None,
    stop_when_holding_s: float | None = None,
    events: list[str] | None = None,
    on_event: Callable[[str], None] | None = None,
    **kwargs: Any,
) -> tuple[FallbackResult, Plan, OffboardReturn]:
    async with connect(url, timeout_s=10) as vehicle:
        await ready(vehicle)
        if params:
            await set_params(vehicle, params)
        setup = await plan_here(vehicle, rule)
        fb = setup.fly(
            vehicle,
            on_event=on_event or (events.append if events is not None else None),
            stop_when_holding_s=stop_when_holding_s,
            **kwargs,
        )
        result = await fb.run()
        return result, setup.plan, fb
