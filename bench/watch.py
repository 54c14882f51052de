"""CPU of `rtlctl return --watch` per minute of flight, against a bare MAVSDK subscription.

Both sides run in the same bench run against their own fresh `rtlctl sim` quad flying a long
Return (3 km out, real time, so telemetry arrives at PX4's usual rates), each in a child process
so that one's CPU never counts against the other. Each child measures its own process CPU
(every thread: MAVSDK's C++ threads included, the simulator excluded) over the same window of
flight after connecting:

- baseline: MAVSDK 4 alone — `Telemetry.subscribe_position` at 10 Hz and nothing else, the least
  a ground station can do to follow a vehicle;
- watch: rtlctl's adapter (all its telemetry callbacks and the raw HEARTBEAT), the monitor, the
  Live dashboard (samples at 10 Hz, redrawn at 5 Hz and on events) into an 80×24 terminal
  (to a StringIO), and the CSV recorder
  — the code `rtlctl return --watch --record` runs.

The children alternate (baseline, watch, baseline, watch, ...) so that drift in machine load
hits both. Prints CPU seconds per minute of flight for each and the ratio watch / baseline.

Usage: python bench/watch.py [--seconds S] [--rounds N] [--stream onboard|normal]

--stream onboard: the sim streams as PX4's API link does (about 400-500 messages/s, issue 17).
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
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RATE_HZ = 10.0
START = "3000,0,30"  # far enough that the return outlasts the window at real time


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# --------------------------------------------------------------------------- children


async def baseline(url: str, seconds: float) -> dict[str, float]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    from rtlctl.vehicle import logsink

    logsink.install()
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.add_any_connection(url)
    system = await m.first_autopilot(timeout_s=15)
    assert system is not None
    telemetry = TelemetryAsync(system)
    await ActionAsync(system).return_to_launch()
    await telemetry.set_rate_position(RATE_HZ)
    samples = 0
    t0, c0, m0 = time.monotonic(), cpu_s(), time.thread_time()
    stream = telemetry.subscribe_position()
    async for _pos in stream:
        samples += 1
        if time.monotonic() - t0 >= seconds:
            break
    wall, cpu, main = time.monotonic() - t0, cpu_s() - c0, time.thread_time() - m0
    await stream.aclose()
    m.destroy()
    return {"wall_s": wall, "cpu_s": cpu, "main_s": main, "samples": samples}


async def watch_loop(url: str, seconds: float) -> dict[str, float]:
    from rich.console import Console

    from rtlctl.base.snapshot import FlightMode
    from rtlctl.core.monitor import Monitor, MonitorConfig
    from rtlctl.core.planning import build_report
    from rtlctl.flows.gather import facts_from_info
    from rtlctl.flows.planreader import read_values
    from rtlctl.flows.trigger import start_of, vehicle_label, wait_for_mode
    from rtlctl.flows.watch import LiveOutput, watch
    from rtlctl.ui import dashboard
    from rtlctl.ui.record import Recorder
    from rtlctl.vehicle import connect

    async with connect(url, 15) as vehicle:
        info = await vehicle.info()
        await vehicle.wait_for_telemetry(5)
        snap = vehicle.snapshot()
        facts = facts_from_info(info, snap)
        report = build_report(
            start=start_of(snap), facts=facts, airframe=facts.airframe, in_fixed_wing=False,
            vehicle_params=await read_values(vehicle), profile_params=None, rule_override=None,
        )
        assert snap.home is not None
        await vehicle.return_to_launch()
        assert await wait_for_mode(vehicle, frozenset({FlightMode.RETURN}), 5.0) is not None
        ctx = dashboard.Context(report.plan, vehicle_label(facts), report.rule_choice.source)
        monitor = Monitor(MonitorConfig(report.plan, snap.home), time.monotonic())
        console = Console(file=io.StringIO(), force_terminal=True, width=80, height=24)
        stop = asyncio.Event()
        with tempfile.TemporaryDirectory() as tmp:
            recorder = Recorder(Path(tmp) / "watch.csv")
            asyncio.get_running_loop().call_later(seconds, stop.set)
            t0, c0, m0 = time.monotonic(), cpu_s(), time.thread_time()
            await watch(vehicle, monitor, ctx, _Null(LiveOutput(console)), recorder=recorder,
                        rate_hz=RATE_HZ, stop=stop)
            wall, cpu, main = time.monotonic() - t0, cpu_s() - c0, time.thread_time() - m0
            rows = recorder.rows
            recorder.close()
    return {"wall_s": wall, "cpu_s": cpu, "main_s": main, "samples": rows}


class _Null:
    """LiveOutput whose console writes to a StringIO; emptied now and then so it stays small."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.n = 0

    def start(self, ctx: object) -> None:
        self.inner.start(ctx)  # type: ignore[attr-defined]

    def update(self, state: object) -> None:
        self.inner.update(state)  # type: ignore[attr-defined]
        self.n += 1
        if self.n % 100 == 0:
            f = self.inner.console.file  # type: ignore[attr-defined]
            f.seek(0)
            f.truncate()

    def finish(self, summary: object) -> None:
        self.inner.finish(summary)  # type: ignore[attr-defined]


def child(kind: str, url: str, seconds: float) -> None:
    from rtlctl.cli.runner import run_async

    fn = baseline if kind == "baseline" else watch_loop
    print(json.dumps(run_async(lambda: fn(url, seconds))), flush=True)


# --------------------------------------------------------------------------- parent


STREAM = ["--stream", "normal"]


def one(kind: str, seconds: float) -> dict[str, float]:
    port = free_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "sim", "--vehicle", "mc", "--start", START,
         "--gcs-port", str(port), *STREAM],
        cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        out = subprocess.run(
            [sys.executable, __file__, "--child", kind, f"udpin://127.0.0.1:{port}",
             "--seconds", str(seconds)],
            cwd=REPO, capture_output=True, text=True, timeout=seconds + 60,
            # this checkout's rtlctl, not whichever one the venv has installed
            env={**os.environ, "PYTHONPATH": str(REPO)},
        )
        if out.returncode != 0:
            raise SystemExit(f"{kind} child failed:\n{out.stderr[-2000:]}")
        result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
        return result
    finally:
        sim.terminate()
        sim.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="flight window per child")
    ap.add_argument("--rounds", type=int, default=2, help="baseline/watch pairs")
    ap.add_argument("--stream", choices=("onboard", "normal"), default="normal")
    ap.add_argument("--child", nargs=2, metavar=("KIND", "URL"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    STREAM[1] = args.stream
    if args.child:
        child(args.child[0], args.child[1], args.seconds)
        return
    per_min: dict[str, list[float]] = {"baseline": [], "watch": []}
    for r in range(args.rounds):
        for kind in ("baseline", "watch"):
            res = one(kind, args.seconds)
            value = res["cpu_s"] / res["wall_s"] * 60.0
            per_min[kind].append(value)
            print(f"round {r + 1} {kind:<8}: {value:6.2f} CPU s per minute of flight "
                  f"({res['samples']:.0f} samples in {res['wall_s']:.0f} s)", flush=True)
    base = statistics.median(per_min["baseline"])
    ours = statistics.median(per_min["watch"])
    print()
    print(f"bare MAVSDK position subscription at 10 Hz: {base:.2f} CPU s / min of flight")
    print(f"rtlctl watch loop (adapter, monitor at 10 Hz, Live dashboard at 5 Hz, recorder): "
          f"{ours:.2f} CPU s / min of flight")
    print(f"ratio watch / baseline: {ours / base:.2f}×  "
          f"({ours / 60 * 100:.1f} % of one core vs {base / 60 * 100:.1f} %)")


if __name__ == "__main__":
    main()
