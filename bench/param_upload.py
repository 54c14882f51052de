"""Upload + verify the seven Return parameters: rtlctl's pipelined path vs a serial loop.

Both run in the same process against the same `rtlctl sim` (two GCS ports), one after the
other, for each link: 0 ms and 100 ms one-way latency, 0 % and 20 % loss per direction.

What is timed is the connected-vehicle part only; process start and discovery are excluded from
both (each side connects once, then uploads N times, alternating two profiles so that every run
really changes all seven values):
- rtlctl: read current values (pipelined PARAM_REQUEST_READ), write all seven (pipelined
  PARAM_SET, echoes collected), read every value back (pipelined) and compare —
  rtlctl.params.upload.execute through rtlctl.vehicle.param_batch, the code `set-params` runs.
- serial: pymavlink PARAM_SET → wait for the PARAM_VALUE echo of that name → next, resending
  after 0.5 s without an echo (what MAVProxy/DroneKit do). The echo is its only verification;
  it does not read the old values first.

Usage: python bench/param_upload.py [--runs N] [--quick]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import statistics
import struct
import subprocess
import sys
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from rtlctl.params.catalogue import SEED_SEVEN, ParamType, spec_for
from rtlctl.params.upload import execute, make_plan
from rtlctl.params.validate import Target
from rtlctl.vehicle import connect
from rtlctl.vehicle.param_batch import BatchParams

PROFILES: tuple[dict[str, float], dict[str, float]] = (
    {"RTL_RETURN_ALT": 40, "RTL_DESCEND_ALT": 15, "RTL_LAND_DELAY": 2, "RTL_MIN_DIST": 10,
     "RTL_CONE_ANG": 45, "COM_RC_OVERRIDE": 1, "NAV_LOITER_RAD": 80},
    {"RTL_RETURN_ALT": 55, "RTL_DESCEND_ALT": 20, "RTL_LAND_DELAY": 3, "RTL_MIN_DIST": 12,
     "RTL_CONE_ANG": 25, "COM_RC_OVERRIDE": 3, "NAV_LOITER_RAD": 90},
)
SERIAL_RESEND_S = 0.5


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def targets(profile: dict[str, float]) -> list[Target]:
    out = []
    for name in SEED_SEVEN:
        spec = spec_for(name)
        assert spec is not None
        x = profile[name]
        v: int | float = int(x) if spec.type is ParamType.INT32 else float(x)
        out.append(Target(name, spec.type, v, "bench", spec))
    return out


async def bench_rtlctl(url: str, runs: int, patience_s: float) -> tuple[list[float], list[float]]:
    """(upload+verify times, times including the read of the old values)"""
    times, totals = [], []
    async with connect(url, 15.0) as vehicle:
        with BatchParams(vehicle) as batch:
            for i in range(runs + 1):
                ts = targets(PROFILES[i % 2])
                t0 = time.perf_counter()
                current = await batch.read([t.name for t in ts], patience_s=patience_s)
                plan = make_plan(ts, current)
                t1 = time.perf_counter()
                report = await execute(plan, batch, patience_s=patience_s)
                t2 = time.perf_counter()
                if not report.ok or (i > 0 and len(plan.writes) != 7):
                    raise SystemExit(f"rtlctl run {i} failed: {report.message}")
                if i > 0:  # the first run warms up the round-trip estimate and caches
                    times.append(t2 - t1)
                    totals.append(t2 - t0)
    return times, totals


def _encode(name: str, value: float) -> tuple[float, int]:
    spec = spec_for(name)
    assert spec is not None
    if spec.type is ParamType.INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0]), 6
    return float(value), 9


def bench_serial(port: int, runs: int) -> list[float]:
    m: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=246,
                                        source_component=190)
    try:
        hb = m.wait_heartbeat(timeout=15)
        if hb is None:
            raise SystemExit("serial: no heartbeat")
        sysid = m.target_system
        times = []
        for i in range(runs + 1):
            profile = PROFILES[i % 2]
            t0 = time.perf_counter()
            for name in SEED_SEVEN:
                raw, mtype = _encode(name, profile[name])
                while True:
                    m.mav.param_set_send(sysid, 1, name.encode(), raw, mtype)
                    deadline = time.monotonic() + SERIAL_RESEND_S
                    got = None
                    while time.monotonic() < deadline:
                        msg = m.recv_match(type="PARAM_VALUE", blocking=True,
                                           timeout=max(0.0, deadline - time.monotonic()))
                        if msg is not None and msg.param_id == name:
                            got = msg
                            break
                    if got is not None:
                        break
            dt = time.perf_counter() - t0
            if i > 0:
                times.append(dt)
        return times
    finally:
        m.close()


def start_sim(ports: list[int], latency_ms: float, loss: float) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "rtlctl", "sim", "--speedup", "1", "--latency", str(latency_ms),
            "--loss", str(loss), "--seed", "7"]
    for p in ports:
        args += ["--gcs-port", str(p)]
    return subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=0, help="uploads per cell (default 20 / 10)")
    ap.add_argument("--quick", action="store_true", help="5 runs per cell")
    opts = ap.parse_args()
    rows = []
    for latency in (0.0, 100.0):
        for loss in (0.0, 0.2):
            runs = opts.runs or (5 if opts.quick else (20 if latency == 0 else 10))
            p_rtl, p_serial = free_port(), free_port()
            sim = start_sim([p_rtl, p_serial], latency, loss)
            try:
                time.sleep(1.0)
                rtl, rtl_total = asyncio.run(
                    bench_rtlctl(f"udpin://127.0.0.1:{p_rtl}", runs, 10.0))
                serial = bench_serial(p_serial, runs)
            finally:
                sim.terminate()
                try:
                    sim.wait(5)
                except subprocess.TimeoutExpired:
                    sim.kill()
            r, s = statistics.median(rtl), statistics.median(serial)
            rt = statistics.median(rtl_total)
            rows.append((latency, loss, runs, r, rt, s))
            print(f"  latency {latency:5.0f} ms loss {loss:4.0%}: rtlctl {r * 1000:8.1f} ms "
                  f"(with old-value read {rt * 1000:.1f} ms)  serial {s * 1000:8.1f} ms",
                  file=sys.stderr, flush=True)
    print()
    print("Upload + verify of the 7 Return parameters (median ms, connected part only)")
    print(f"{'one-way latency':>16} {'loss':>5} {'runs':>5} {'rtlctl':>9} {'serial':>9} "
          f"{'ratio':>6} {'rtlctl+old':>11} {'ratio':>6}")
    for latency, loss, runs, r, rt, s in rows:
        print(f"{latency:>13.0f} ms {loss:>5.0%} {runs:>5} {r * 1000:>9.1f} {s * 1000:>9.1f} "
              f"{r / s:>6.2f} {rt * 1000:>11.1f} {rt / s:>6.2f}")
    print()
    print("rtlctl     = upload + verify (rtlctl.params.upload.execute): every PARAM_SET at once,")
    print("             each parameter read back with its own PARAM_REQUEST_READ after its echo;")
    print("rtlctl+old = the same plus the pipelined read of the old values that set-params does")
    print("             first (for the change table and the rollback);")
    print(f"serial     = PARAM_SET -> echo, one parameter at a time, resend after "
          f"{SERIAL_RESEND_S} s; the echo is its only check.")
    print("ratio = rtlctl / serial (below 1: rtlctl is faster).")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
