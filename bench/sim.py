"""Benchmark `rtlctl sim`: CPU seconds per simulated minute at speedup 1 and 20, and the
telemetry rates it actually sends (counted by a pymavlink listener in the same run).

    python bench/sim.py [--seconds 8]

The vehicle flies a Return the whole time (spawned 300 m out, Return commanded at once), so
physics, the phase machine and every stream are exercised. CPU is read from /proc for the sim
process only, after its startup line (imports excluded).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import TypedDict

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

REPO = Path(__file__).resolve().parent.parent
TICKS = os.sysconf("SC_CLK_TCK")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime + stime


class SimRun(TypedDict):
    speedup: float
    wall_s: float
    cpu_s: float
    cpu_fraction: float
    cpu_s_per_sim_min: float
    rates_hz: dict[str, float]
    sim_time_s: object


def run(speedup: float, seconds: float) -> SimRun:
    port = _free_port()
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=245, source_component=190, dialect="common"
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "sim", "--gcs-port", str(port), "--speedup",
         f"{speedup:g}", "--start", "300,0,20"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=str(REPO),
    )
    assert proc.stdout is not None and proc.stdin is not None
    proc.stdout.readline()  # startup line
    try:
        hb = conn.wait_heartbeat(timeout=10)
        assert hb is not None, "no heartbeat from the sim"
        conn.mav.command_long_send(1, 1, 176, 0, 1, 4, 5, 0, 0, 0, 0)  # Return
        counts: Counter[str] = Counter()
        cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
        while time.monotonic() - t0 < seconds:
            msg = conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None:
                counts[msg.get_type()] += 1
        wall = time.monotonic() - t0
        cpu = _cpu_s(proc.pid) - cpu0
        proc.stdin.write("stats\n")
        proc.stdin.flush()
        stats: dict[str, object] = {}
        for line in proc.stdout:
            if line.startswith("{"):
                stats = json.loads(line)
                break
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        conn.close()
    sim_minutes = wall * speedup / 60.0
    return {
        "speedup": speedup,
        "wall_s": wall,
        "cpu_s": cpu,
        "cpu_fraction": cpu / wall,
        "cpu_s_per_sim_min": cpu / sim_minutes,
        "rates_hz": {k: v / wall for k, v in sorted(counts.items())},
        "sim_time_s": stats.get("sim_time_s"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="wall seconds per speedup")
    args = ap.parse_args()
    results = [run(s, args.seconds) for s in (1.0, 20.0)]
    base = results[0]
    print(f"rtlctl sim benchmark ({args.seconds:g} s wall per speedup, flying a Return)")
    for r in results:
        ratio = r["cpu_fraction"] / max(base["cpu_fraction"], 1e-9)
        print(
            f"  speedup {r['speedup']:>4g}: {r['cpu_s_per_sim_min']:.3f} CPU s per simulated "
            f"minute; {100 * r['cpu_fraction']:.1f}% of one core "
            f"({ratio:.2f}x the speedup-1 load)"
        )
    print("  telemetry actually received per second (speedup 1 | speedup 20):")
    names = sorted(set(results[0]["rates_hz"]) | set(results[1]["rates_hz"]))
    for name in names:
        a = results[0]["rates_hz"].get(name, 0.0)
        b = results[1]["rates_hz"].get(name, 0.0)
        print(f"    {name:<22} {a:6.2f} | {b:6.2f}")


if __name__ == "__main__":
    main()
