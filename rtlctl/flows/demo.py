"""`rtlctl demo`: the whole story on a simulated quad in under a minute, nothing to install.

It runs exactly what a crew runs — the parameter upload of `set-params` and the `return --watch`
workflow — against the bundled simulator started in-process and sped up, over one MAVSDK
connection (two on one UDP port would silently steal each other's packets, mavsdk4-notes.md
pitfall 8).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rtlctl.base.errors import RefusedError, TimeoutError_, UsageError
from rtlctl.base.snapshot import GeoPoint
from rtlctl.core.returnlogic import offset_deg

if TYPE_CHECKING:
    from rtlctl.base.snapshot import Snapshot
    from rtlctl.flows.watch import Output
    from rtlctl.vehicle import Vehicle

DEFAULT_PROFILE = Path(__file__).resolve().parents[2] / "examples" / "profiles" / "default.yaml"
DEFAULT_SPEEDUP = 4.0
TAKEOFF_ALT_M = 20.0
OUT_NORTH_M = 120.0
OUT_EAST_M = 40.0
STEP_TIMEOUT_S = 60.0  # wall seconds for each of take-off and fly-out


@dataclass(frozen=True)
class DemoRequest:
    profile: Path = DEFAULT_PROFILE
    speedup: float = DEFAULT_SPEEDUP
    as_json: bool = False
    record: Path | None = None


def free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def check_demo(req: DemoRequest) -> None:
    if not req.profile.is_file():
        raise UsageError(
            f"--profile {req.profile}: no such file; run from the repository or pass "
            "--profile examples/profiles/default.yaml"
        )
    if not 1.0 <= req.speedup <= 50.0:
        raise UsageError(f"--speedup {req.speedup:g}: give a value from 1 to 50")
    if req.record is not None:
        from rtlctl.ui.record import check_path

        check_path(req.record)  # before the simulator starts: exit 2 means nothing flew


def clock_note(speedup: float) -> str:
    """The plan's "about N s" and each line's eta are flight time — what a real vehicle would
    take — while the [t s] stamps are the wall clock, which the simulator outruns `speedup`×."""
    if speedup == 1.0:
        return "times: the [t s] stamps, eta and the plan's estimate are all real seconds"
    return (
        f"times: [t s] stamps are wall-clock seconds; eta and the plan's 'about N s' are flight "
        f"seconds, which pass {speedup:g}× faster here (physics {speedup:g}× real time)"
    )


def _say(req: DemoRequest, text: str) -> None:
    stream = sys.stderr if req.as_json else sys.stdout
    stream.write(f"demo: {text}\n")
    stream.flush()


async def _until(
    vehicle: Vehicle, done: Callable[[Snapshot], bool], what: str,
    timeout_s: float = STEP_TIMEOUT_S,
) -> None:
    deadline = time.monotonic() + timeout_s
    async for snap in vehicle.snapshots(10):
        if done(snap):
            return
        if time.monotonic() > deadline:
            raise TimeoutError_(f"demo: the simulated vehicle did not {what}; try again")


async def _apply_profile(req: DemoRequest, vehicle: Vehicle) -> None:
    from rtlctl.params.session import Context, SetRequest, run_set_params

    async def yes(*_args: Any) -> bool:
        return True

    report = await run_set_params(
        SetRequest(profile_path=str(req.profile), timeout_s=10.0), Context(), yes, vehicle
    )
    if not report.ok:
        raise RefusedError(f"demo: applying {req.profile.name} failed: {report.message}")
    _say(req, f"applied {req.profile.name}: {report.message}")


async def run_demo(req: DemoRequest, *, output: Output | None = None) -> int:
    from rtlctl.core.monitor import distance_to
    from rtlctl.flows.returning import ReturnRequest, run_return
    from rtlctl.sim import SimConfig, Simulator
    from rtlctl.vehicle import connect

    check_demo(req)
    flight_port = free_port()
    sim = Simulator(
        SimConfig(
            vehicle="mc",
            speedup=req.speedup,
            gcs_ports=(flight_port,),
            log=lambda _line: None,
        )
    ).start()
    try:
        _say(
            req, f"simulated PX4 1.16 quad started in-process (physics {req.speedup:g}× real time)"
        )
        async with connect(f"udpin://127.0.0.1:{flight_port}", 15.0) as vehicle:
            await vehicle.wait_for_telemetry(5.0)
            snap = vehicle.snapshot()
            if snap.home is None:
                raise RefusedError("demo: the simulated vehicle has no home; try again")
            home = snap.home
            _say(req, f"arming and taking off to {TAKEOFF_ALT_M:g} m")
            await vehicle.arm()
            await vehicle.takeoff(TAKEOFF_ALT_M)
            await _until(
                vehicle,
                lambda s: s.alt_rel_m is not None and s.alt_rel_m > TAKEOFF_ALT_M - 1.0,
                "reach its take-off altitude",
            )
            lat, lon = offset_deg(home.lat_deg, home.lon_deg, OUT_NORTH_M, OUT_EAST_M)
            out_m = math.hypot(OUT_NORTH_M, OUT_EAST_M)
            _say(req, f"flying out {out_m:.0f} m from home")
            await vehicle.goto(lat, lon, home.alt_amsl_m + TAKEOFF_ALT_M)
            target = GeoPoint(lat, lon, home.alt_amsl_m + TAKEOFF_ALT_M)
            await _until(
                vehicle,
                lambda s: s.position is not None and distance_to(target, s.position) < 3.0,
                "reach the fly-out point",
            )
            _say(req, f"applying {req.profile.name} (set-params: validate, write, read back)")
            await _apply_profile(req, vehicle)
            _say(req, "triggering Return and watching it to touchdown")
            _say(req, clock_note(req.speedup))
            ret = ReturnRequest(
                connect_url=f"udpin://127.0.0.1:{flight_port}",
                watch=True,
                yes=True,
                as_json=req.as_json,
                record=req.record,
                timeout_s=10.0,
            )
            return await run_return(ret, vehicle, output=output)
    finally:
        import asyncio

        await asyncio.to_thread(sim.stop)
