"""Bench of the offboard fallback, as the simulated vehicle sees it.

Prints: the setpoint rate and inter-arrival jitter the sim received over a whole return (target
>= 10 Hz, p99 < 150 ms); CPU of the rtlctl process per vehicle while the fallback flies, against
the same process merely connected (telemetry only) for the same time, as a ratio; and the time
from a pilot takeover (the `sticks` fault hook) to the last setpoint the sim received.

    python bench/fallback.py [--speedup 5] [--trials 3]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rtlctl.base.errors import PilotTookOverError  # noqa: E402
from rtlctl.vehicle import connect  # noqa: E402
from tests.conftest import SimProcess, start_sim  # noqa: E402
from tests.fallback_support import fly_fallback  # noqa: E402


def whole_return(speedup: float) -> dict[str, object]:
    sim: SimProcess = start_sim(vehicle="mc", start=(300, 0, 15), no_rtl=True, speedup=speedup)
    try:
        sim.send("param RTL_RETURN_ALT 30")
        cpu0, wall0 = time.process_time(), time.monotonic()
        result, _plan, _fb = asyncio.run(fly_fallback(sim.connect_url))
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        off = sim.stats()["offboard"]

        async def idle() -> None:  # baseline: connected, telemetry flowing, no fallback
            async with connect(sim.connect_url, timeout_s=10) as vehicle:
                await vehicle.wait_for_telemetry(5)
                await asyncio.sleep(wall)

        b_cpu0 = time.process_time()
        asyncio.run(idle())
        base_cpu = time.process_time() - b_cpu0
        p50 = float(off["interval_p50_ms"])
        return {
            "ending": result.ending,
            "setpoints_received": off["count"],
            "rate_hz_while_streaming": round(1000.0 / p50, 1),
            # the stream rightly stops once the autopilot's Land engages, and the wall time
            # includes connecting and reading parameters: a lower bound
            "setpoints_per_wall_s_whole_run": round(off["count"] / wall, 1),
            "interval_p50_ms": off["interval_p50_ms"],
            "interval_p99_ms": off["interval_p99_ms"],
            "interval_max_ms": off["interval_max_ms"],
            "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 3),
            "cpu_percent": round(100 * cpu / wall, 1),
            "baseline_cpu_percent": round(100 * base_cpu / wall, 1),
            "cpu_ratio_vs_connected": round(cpu / max(base_cpu, 1e-6), 2),
        }
    finally:
        sim.stop()


def takeover_latency(speedup: float) -> float:
    sim = start_sim(vehicle="mc", start=(150, 0, 20), no_rtl=True, speedup=speedup)
    try:
        marks: dict[str, float] = {}

        def on_event(text: str) -> None:
            if text.startswith("FALLBACK: return at") and "t" not in marks:
                sim.send("sticks")
                marks["t"] = float(sim.stats()["wall_s"])

        with contextlib.suppress(PilotTookOverError):
            asyncio.run(fly_fallback(sim.connect_url, on_event=on_event))
        time.sleep(4.0)  # MAVSDK's own re-send would show within 3.5 s
        last = float(sim.stats()["offboard"]["last_rx_wall_s"])
        return max(0.0, last - marks["t"]) * 1000.0
    finally:
        sim.stop()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--trials", type=int, default=3)
    args = ap.parse_args()
    whole = whole_return(args.speedup)
    print(f"whole return (mc, 300 m out, sim speedup {args.speedup:g}):")
    print(json.dumps(whole, indent=2))
    lat = [takeover_latency(args.speedup) for _ in range(args.trials)]
    trials = ", ".join(f"{x:.1f}" for x in lat)
    print(
        f"pilot takeover -> last setpoint received (ms), {len(lat)} trials: {trials}; "
        f"median {statistics.median(lat):.1f}, max {max(lat):.1f}"
    )


if __name__ == "__main__":
    main()
