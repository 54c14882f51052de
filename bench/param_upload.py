"""Upload + verify the seven Return parameters: rtlctl's pipelined path vs a serial loop.

Both run in the same process against the same `rtlctl sim` (two GCS ports) for each link:
0 ms and 100 ms one-way latency, 0 % and 20 % loss per direction. The two take turns in blocks
(rtlctl, serial, rtlctl, serial, ...), so both see the same machine load (2 shared cores: the
load drifts within seconds). The serial loop runs in a process of its own, as MAVProxy would,
and only while rtlctl is disconnected: a connected MAVSDK instance alone, idle, makes it up to
twice as slow (its threads take every PARAM_VALUE the sim sends to all links).

What is timed is the connected-vehicle part only; process start and discovery are excluded from
both, and the first upload of each rtlctl block warms up and is not counted. The uploads write
two profiles in turn, so every upload really changes all seven values:
- rtlctl: write all seven and verify them — each PARAM_SET with its PARAM_REQUEST_READ right
  behind it, all in one burst, and each parameter verified by a read's answer
  (rtlctl.params.upload.execute through rtlctl.params.batch, the code `set-params` runs);
  "rtlctl+old" adds the read of the old values that comes first (session.read_current).
- serial: pymavlink PARAM_SET → wait for the PARAM_VALUE echo of that name → next, resending
  after 0.5 s without an echo (what MAVProxy/DroneKit do). The echo is its only verification;
  it does not read the old values first.

`--autopilot ardupilot` runs the same against `rtlctl sim --autopilot ardupilot` with seven of
ArduCopter's RTL parameters (INT32, INT16 and REAL32, C-cast on the wire, both sides); the default
runs both autopilots.

Usage: python bench/param_upload.py [--runs N] [--quick] [--autopilot px4|ardupilot]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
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

from rtlctl.base.paramcodec import ParamType
from rtlctl.core.autopilots import ARDUPILOT, PX4, Autopilot
from rtlctl.core.catalogue import ParamSpec
from rtlctl.core.settings import Target
from rtlctl.params.session import batch_for, read_current
from rtlctl.params.upload import execute, make_plan
from rtlctl.vehicle import connect

PX4_PROFILES: tuple[dict[str, float], dict[str, float]] = (
    {"RTL_RETURN_ALT": 40, "RTL_DESCEND_ALT": 15, "RTL_LAND_DELAY": 2, "RTL_MIN_DIST": 10,
     "RTL_CONE_ANG": 45, "COM_RC_OVERRIDE": 1, "NAV_LOITER_RAD": 80},
    {"RTL_RETURN_ALT": 55, "RTL_DESCEND_ALT": 20, "RTL_LAND_DELAY": 3, "RTL_MIN_DIST": 12,
     "RTL_CONE_ANG": 25, "COM_RC_OVERRIDE": 3, "NAV_LOITER_RAD": 90},
)
# ArduCopter 4.6's seven (its own names and units: cm, ms, cm/s)
ARDUPILOT_PROFILES: tuple[dict[str, float], dict[str, float]] = (
    {"RTL_ALT": 4000, "RTL_ALT_FINAL": 0, "RTL_CLIMB_MIN": 0, "RTL_CONE_SLOPE": 3,
     "RTL_LOIT_TIME": 2000, "RTL_SPEED": 0, "WPNAV_SPEED": 1000},
    {"RTL_ALT": 5500, "RTL_ALT_FINAL": 200, "RTL_CLIMB_MIN": 100, "RTL_CONE_SLOPE": 2.5,
     "RTL_LOIT_TIME": 3000, "RTL_SPEED": 500, "WPNAV_SPEED": 800},
)
PROFILES_OF: dict[str, tuple[dict[str, float], dict[str, float]]] = {
    "px4": PX4_PROFILES, "ardupilot": ARDUPILOT_PROFILES}
FAMILY_OF: dict[str, Autopilot] = {"px4": PX4, "ardupilot": ARDUPILOT}
SERIAL_RESEND_S = 0.5


def _spec(name: str, autopilot: Autopilot = PX4) -> ParamSpec:
    spec = autopilot.catalogue.spec_for(name, None)
    assert spec is not None
    return spec


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def targets(profile: dict[str, float], autopilot: Autopilot = PX4) -> list[Target]:
    out = []
    for name in profile:
        spec = _spec(name, autopilot)
        x = profile[name]
        v: int | float = int(x) if spec.type is ParamType.INT32 else float(x)
        out.append(Target(name, spec.type, v, "bench", spec))
    return out


def _encode(name: str, value: float, autopilot: Autopilot = PX4) -> tuple[float, int]:
    spec = _spec(name, autopilot)
    if spec.type is ParamType.INT32 and autopilot is PX4:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0]), 6
    if spec.type is ParamType.INT32:  # C-cast, in the parameter's own width
        return float(int(value)), {8: 2, 16: 4}.get(spec.int_bits, 6)
    return float(value), 9


class SerialLoop:
    """The MAVProxy/DroneKit way, with pymavlink on its own GCS port."""

    def __init__(self, port: int, autopilot: Autopilot = PX4) -> None:
        self.autopilot = autopilot
        self.m: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=246,
                                                 source_component=190)
        if self.m.wait_heartbeat(timeout=15) is None:
            raise SystemExit("serial: no heartbeat")
        self.sysid = self.m.target_system

    def upload(self, profile: dict[str, float]) -> float:
        m = self.m
        while m.recv_match(blocking=False) is not None:
            pass  # echoes of rtlctl's writes (the sim tells every link): not ours to count
        t0 = time.perf_counter()
        for name in profile:
            raw, mtype = _encode(name, profile[name], self.autopilot)
            while True:
                m.mav.param_set_send(self.sysid, 1, name.encode(), raw, mtype)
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
        return time.perf_counter() - t0

    def close(self) -> None:
        self.m.close()


def serial_worker(port: int, autopilot: str = "px4") -> None:
    """`--serial-worker PORT`: one serial upload per "go N" line on stdin (N: the profile),
    its time on stdout."""
    serial = SerialLoop(port, FAMILY_OF[autopilot])
    profiles = PROFILES_OF[autopilot]
    print("ready", flush=True)
    for line in sys.stdin:
        word, _, profile = line.partition(" ")
        if word != "go":
            break
        print(f"{serial.upload(profiles[int(profile)]):.9f}", flush=True)
    serial.close()


class SerialProcess:
    def __init__(self, port: int, autopilot: str = "px4") -> None:
        self.proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--serial-worker", str(port),
             "--autopilot", autopilot],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if self._line() != "ready":
            raise SystemExit("serial worker did not start")

    def _line(self) -> str:
        assert self.proc.stdout is not None
        return self.proc.stdout.readline().strip()

    def upload(self, profile: int) -> float:
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"go {profile}\n")
        self.proc.stdin.flush()
        return float(self._line())

    def close(self) -> None:
        with contextlib.suppress(OSError):
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


async def rtlctl_block(url: str, runs: int, patience_s: float, turn: int,
                       autopilot: str = "px4") -> tuple[list[float], list[float], int]:
    """One connection, a warm-up upload and `runs` counted ones: (upload+verify times, the same
    with the read of the old values, the next turn)."""
    times, totals = [], []
    family, profiles = FAMILY_OF[autopilot], PROFILES_OF[autopilot]
    async with connect(url, 15.0) as vehicle:
        with batch_for(vehicle, family) as batch:  # the set-params transport, its encoding
            names = list(profiles[0])
            for i in range(runs + 1):
                ts = targets(profiles[turn % 2], family)
                turn += 1
                t0 = time.perf_counter()
                current, _missing = await read_current(batch, names, patience_s)
                plan = make_plan(ts, current)
                t1 = time.perf_counter()
                report = await execute(plan, batch, patience_s=patience_s)
                t2 = time.perf_counter()
                if not report.ok or (len(plan.writes) != 7 and turn > 1):
                    raise SystemExit(f"rtlctl upload failed: {report.message}")
                if i > 0:  # the first upload warms up the round-trip estimate and caches
                    times.append(t2 - t1)
                    totals.append(t2 - t0)
    return times, totals, turn


def bench_cell(url: str, serial_port: int, runs: int, blocks: int, patience_s: float,
               autopilot: str = "px4") -> tuple[list[float], list[float], list[float]]:
    """(rtlctl upload+verify times, the same including the read of the old values, serial)"""
    times: list[float] = []
    totals: list[float] = []
    serial_times: list[float] = []
    serial = SerialProcess(serial_port, autopilot)
    turn = 0
    try:
        for b in range(blocks):
            n = runs // blocks + (1 if b < runs % blocks else 0)
            t, tt, turn = asyncio.run(rtlctl_block(url, n, patience_s, turn, autopilot))
            times += t
            totals += tt
            time.sleep(0.2)  # the last answers of rtlctl's block arrive at the disconnected port
            for _ in range(n):
                serial_times.append(serial.upload(turn % 2))
                turn += 1
    finally:
        serial.close()
    return times, totals, serial_times


def start_sim(ports: list[int], latency_ms: float, loss: float, autopilot: str = "px4"
              ) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "rtlctl", "sim", "--speedup", "1", "--latency", str(latency_ms),
            "--loss", str(loss), "--seed", "7", "--autopilot", autopilot]
    for p in ports:
        args += ["--gcs-port", str(p)]
    return subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=0, help="uploads per cell (default 20 / 10)")
    ap.add_argument("--quick", action="store_true", help="5 runs per cell")
    ap.add_argument("--latency", type=float, action="append",
                    help="one-way latency in ms (repeatable; default 0 and 100)")
    ap.add_argument("--loss", type=float, action="append",
                    help="loss per direction, 0..1 (repeatable; default 0 and 0.2)")
    ap.add_argument("--blocks", type=int, default=4,
                    help="turns each side takes per cell (default 4)")
    ap.add_argument("--autopilot", action="append", choices=("px4", "ardupilot"),
                    help="the sim's autopilot (repeatable; default both)")
    ap.add_argument("--serial-worker", type=int, help=argparse.SUPPRESS)
    opts = ap.parse_args()
    if opts.serial_worker is not None:
        serial_worker(opts.serial_worker, (opts.autopilot or ["px4"])[0])
        return
    for autopilot in opts.autopilot or ("px4", "ardupilot"):
        bench_autopilot(autopilot, opts)


def bench_autopilot(autopilot: str, opts: argparse.Namespace) -> None:
    rows = []
    for latency in opts.latency or (0.0, 100.0):
        for loss in opts.loss or (0.0, 0.2):
            runs = opts.runs or (5 if opts.quick else (20 if latency == 0 else 10))
            p_rtl, p_serial = free_port(), free_port()
            sim = start_sim([p_rtl, p_serial], latency, loss, autopilot)
            try:
                time.sleep(1.0)
                rtl, rtl_total, serial = bench_cell(
                    f"udpin://127.0.0.1:{p_rtl}", p_serial, runs, opts.blocks, 10.0, autopilot)
            finally:
                sim.terminate()
                try:
                    sim.wait(5)
                except subprocess.TimeoutExpired:
                    sim.kill()
            r, s = statistics.median(rtl), statistics.median(serial)
            rt = statistics.median(rtl_total)
            rows.append((latency, loss, runs, r, rt, s))
            print(f"  {autopilot} latency {latency:5.0f} ms loss {loss:4.0%}: "
                  f"rtlctl {r * 1000:8.1f} ms "
                  f"(with old-value read {rt * 1000:.1f} ms)  serial {s * 1000:8.1f} ms",
                  file=sys.stderr, flush=True)
    print()
    print(f"{FAMILY_OF[autopilot].family} sim: upload + verify of 7 Return parameters "
          "(median ms, connected part only)")
    print(f"{'one-way latency':>16} {'loss':>5} {'runs':>5} {'rtlctl':>9} {'serial':>9} "
          f"{'ratio':>6} {'rtlctl+old':>11} {'ratio':>6}")
    for latency, loss, runs, r, rt, s in rows:
        print(f"{latency:>13.0f} ms {loss:>5.0%} {runs:>5} {r * 1000:>9.1f} {s * 1000:>9.1f} "
              f"{r / s:>6.2f} {rt * 1000:>11.1f} {rt / s:>6.2f}")
    print()
    print("rtlctl     = upload + verify (rtlctl.params.upload.execute): each PARAM_SET with its")
    print("             PARAM_REQUEST_READ right behind it, in one burst; verified by the read;")
    print("rtlctl+old = the same plus the pipelined read of the old values that set-params does")
    print("             first (for the change table and the rollback);")
    print(f"serial     = PARAM_SET -> echo, one parameter at a time, resend after "
          f"{SERIAL_RESEND_S} s; the echo is its only check.")
    print("ratio = rtlctl / serial (below 1: rtlctl is faster).")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
