"""`python bench/fleet.py watch`: rtlctl's CPU per vehicle-minute while watching 1, 5 and 20
vehicles return, against bare MAVSDK position subscriptions at the same rate.

Each side runs in a child process of its own against its own `rtlctl sim --fleet N` (every
vehicle 3 km from its home, real time, so telemetry comes at PX4's rates and the returns outlast
the window), and measures its own process CPU (MAVSDK's C++ threads included, the sim excluded)
over the same window after every vehicle is being watched:

- baseline: one Mavsdk, each system's `Telemetry.subscribe_position` at 10 Hz and nothing else;
- watch: what `rtlctl watch --all` runs — the Fleet adapter, each vehicle's watch loop (monitor
  at 10 Hz) and the one fleet table (rtlctl.ui.dashboard.fleet at 2 Hz, into an 80×24 terminal
  kept in memory).

The children alternate (baseline, watch, for each fleet size) so machine load hits both sides.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RATE_HZ = 10.0
START = "3000,0,30"


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --------------------------------------------------------------------------- children


async def baseline(url: str, n: int, seconds: float) -> dict[str, float]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    from rtlctl.vehicle import logsink

    logsink.install()
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.add_any_connection(url)
    deadline = time.monotonic() + 20
    systems: list[object] = []
    while time.monotonic() < deadline:
        systems = [s for s in m._mavsdk.get_systems() if s.has_autopilot()]
        if len(systems) >= n:
            break
        await asyncio.sleep(0.2)
    assert len(systems) >= n, f"heard {len(systems)} of {n} systems"
    samples = 0

    async def follow(raw: object, t0: float) -> None:
        nonlocal samples
        system = System(raw)
        telemetry = TelemetryAsync(system)
        await ActionAsync(system).return_to_launch()
        await telemetry.set_rate_position(RATE_HZ)
        stream = telemetry.subscribe_position()
        async for _pos in stream:
            samples += 1
            if time.monotonic() - t0 >= seconds + 3:
                break
        await stream.aclose()

    start = time.monotonic()
    tasks = [asyncio.create_task(follow(raw, start)) for raw in systems[:n]]
    await asyncio.sleep(3.0)  # every stream under way
    t0, c0 = time.monotonic(), cpu_s()
    await asyncio.sleep(seconds)
    wall, cpu = time.monotonic() - t0, cpu_s() - c0
    await asyncio.gather(*tasks, return_exceptions=True)
    m.destroy()
    return {"wall_s": wall, "cpu_s": cpu, "samples": samples}


async def watch_all(url: str, n: int, seconds: float) -> dict[str, float]:
    from rich.console import Console

    from rtlctl.base.interrupts import interrupt_event
    from rtlctl.base.selection import Selection
    from rtlctl.flows.fleetwatch import run_fleet
    from rtlctl.flows.returning import ReturnRequest
    from rtlctl.vehicle import connect_fleet

    console = Console(file=io.StringIO(), force_terminal=True, width=80, height=24)
    req = ReturnRequest(connect_url=url, timeout_s=15, watch=True, yes=True)
    async with connect_fleet(url, 15, Selection(all=True)) as fleet:
        vehicles = list(fleet)
        assert len(vehicles) == n, f"heard {len(vehicles)} of {n}"
        await asyncio.gather(*(v.wait_for_telemetry(5) for v in vehicles))
        await asyncio.gather(*(v.return_to_launch() for v in vehicles))
        result: dict[str, float] = {}
        with interrupt_event() as stop:

            async def window() -> None:
                await asyncio.sleep(4.0)  # every vehicle attached and watched
                t0, c0 = time.monotonic(), cpu_s()
                for _ in range(int(seconds)):
                    await asyncio.sleep(1.0)
                    console.file.seek(0)  # keep the in-memory terminal small
                    console.file.truncate()
                result.update(wall_s=time.monotonic() - t0, cpu_s=cpu_s() - c0)
                stop.set()

            timer = asyncio.create_task(window())
            code, _results = await run_fleet(req, vehicles, attach=True, console=console)
            await timer
    result["exit_code"] = int(code)
    return result


def child(kind: str, url: str, n: int, seconds: float) -> None:
    from rtlctl.cli.runner import run_async

    fn = baseline if kind == "baseline" else watch_all
    print(json.dumps(run_async(lambda: fn(url, n, seconds))), flush=True)


# --------------------------------------------------------------------------- parent


def one(kind: str, n: int, seconds: float) -> dict[str, float]:
    port = free_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "sim", "--fleet", str(n), "--start", START,
         "--gcs-port", str(port)],
        cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        out = subprocess.run(
            [sys.executable, __file__, "--child", kind, f"udpin://127.0.0.1:{port}", str(n),
             "--seconds", str(seconds)],
            cwd=REPO, capture_output=True, text=True, timeout=seconds + 90,
            env={**os.environ, "PYTHONPATH": str(REPO)},  # this checkout's rtlctl
        )
        if out.returncode != 0:
            raise SystemExit(f"{kind} child failed:\n{out.stderr[-2000:]}")
        result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
        return result
    finally:
        sim.terminate()
        sim.wait(timeout=10)


def run(args: argparse.Namespace) -> list[str]:
    sizes = args.vehicles or [1, 5, 20]
    per_vm: dict[tuple[str, int], list[float]] = {}
    for _ in range(args.rounds):
        for n in sizes:
            for kind in ("baseline", "watch"):
                res = one(kind, n, args.seconds)
                per_vm.setdefault((kind, n), []).append(res["cpu_s"] / res["wall_s"] * 60 / n)
    lines = [f"watch --all vs bare MAVSDK position subscriptions at {RATE_HZ:g} Hz, "
             f"{args.seconds:g} s windows, median of {args.rounds} (CPU s per vehicle-minute)"]
    first = None
    for n in sizes:
        base = statistics.median(per_vm[("baseline", n)])
        ours = statistics.median(per_vm[("watch", n)])
        first = first or ours
        lines.append(f"  {n:2d} vehicles: watch {ours:.3f}, baseline {base:.3f}, ratio "
                     f"{ours / base:.2f}; per vehicle {ours / first:.2f}× one vehicle's")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--child", nargs=3, metavar=("KIND", "URL", "N"), help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--vehicles", type=int, action="append")
    args = ap.parse_args()
    if args.child:
        child(args.child[0], args.child[1], int(args.child[2]), args.seconds)
        return
    print("\n".join(run(args)))


if __name__ == "__main__":
    main()
