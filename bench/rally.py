"""Upload 10 rally points over a bad link: rtlctl's verified upload vs a plain pymavlink one.

Both run in the same run against the same `rtlctl sim --latency 100 --loss 0.2 --seed S` (two
GCS ports: each side has its own link, loss and latency in both directions), taking turns in
blocks so both see the same machine load. Between blocks the bench waits 5.5 s, PX4's protocol
timeout, so neither side inherits a transfer the other left half-open (a lost final ack keeps
PX4 busy for 5 s).

- rtlctl: `rtlctl.rally.upload.execute` through `VehicleRallyIO` — the code `rally set` runs
  after the confirmation: MAVSDK MissionRaw upload (MISSION_COUNT → MISSION_REQUEST_INT →
  MISSION_ITEM_INT … → MISSION_ACK), then a full download and comparison. "rtlctl+old" adds the
  download of the previous points that `rally set` does first (for the table and the restore).
- pymavlink: MISSION_COUNT, answer each MISSION_REQUEST_INT with its item, until the MISSION_ACK;
  the last message is re-sent after 0.5 s of silence and a refused (busy) upload restarts after
  0.5 s, as a careful ground station would. Timed twice: the upload alone (the ACK as its only
  check, what most tools do) and with a read-back of its own (the same work rtlctl does).

What is timed is the connected part only (discovery excluded); the first rtlctl upload of each
block warms up and is not counted. Consecutive uploads alternate between two sets of points, so
every upload changes all ten.

Usage: python bench/rally.py [--runs N] [--latency MS] [--loss P] [--seed S]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from rtlctl.base.waypoints import RallyPoint
from rtlctl.core.returnlogic import offset_deg
from rtlctl.rally.session import VehicleRallyIO
from rtlctl.rally.upload import execute
from rtlctl.rally.validate import mismatch
from rtlctl.vehicle import connect

HOME = (47.397742, 8.545594)
RESEND_S = 0.5
SETTLE_S = 5.5  # PX4's MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT, plus a little


def point_sets(n: int) -> tuple[tuple[RallyPoint, ...], tuple[RallyPoint, ...]]:
    def ring(radius_m: float, alt_m: float) -> tuple[RallyPoint, ...]:
        out = []
        for i in range(n):
            north, east = radius_m * (1 + i / n), radius_m * (i - n / 2) / n
            lat, lon = offset_deg(HOME[0], HOME[1], north, east)
            out.append(RallyPoint(round(lat, 7), round(lon, 7), alt_m + i, 3))
        return tuple(out)

    return ring(150.0, 30.0), ring(220.0, 40.0)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PlainUpload:
    """A plain pymavlink mission-protocol client on its own GCS port."""

    def __init__(self, port: int) -> None:
        self.m: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=246,
                                                 source_component=190, dialect="common")
        if self.m.wait_heartbeat(timeout=20) is None:
            raise SystemExit("pymavlink: no heartbeat from the sim")
        self.target = self.m.target_system

    def upload(self, points: tuple[RallyPoint, ...], deadline_s: float = 120.0) -> float:
        m = self.m
        while m.recv_match(blocking=False) is not None:
            pass
        t0 = time.perf_counter()
        deadline = time.monotonic() + deadline_s
        while time.monotonic() < deadline:
            result = self._attempt(points, deadline)
            if result == M.MAV_MISSION_ACCEPTED:
                return time.perf_counter() - t0
            time.sleep(RESEND_S)  # refused (busy): start again
        raise SystemExit("pymavlink: upload never acknowledged")

    def _attempt(self, points: tuple[RallyPoint, ...], deadline: float) -> int | None:
        m, n = self.m, len(points)
        last: Any = M.MAVLink_mission_count_message(self.target, 1, n, 2)
        m.mav.send(last)
        while time.monotonic() < deadline:
            msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                               blocking=True, timeout=RESEND_S)
            if msg is None:
                m.mav.send(last)
                continue
            if msg.get_type() == "MISSION_ACK":
                return int(msg.type)
            seq = int(msg.seq)
            if seq >= n or int(getattr(msg, "mission_type", 0)) != 2:
                continue
            p = points[seq]
            last = M.MAVLink_mission_item_int_message(
                self.target, 1, seq, p.frame, 5100, 0, 1, 0, 0, 0, 0, round(p.lat_deg * 1e7),
                round(p.lon_deg * 1e7), p.alt_m, 2)
            m.mav.send(last)
        return None

    def download(self, deadline_s: float = 120.0) -> tuple[RallyPoint, ...]:
        """MISSION_REQUEST_LIST, then each item by MISSION_REQUEST_INT, re-sent after 0.5 s of
        silence; the ack at the end."""
        m = self.m
        deadline = time.monotonic() + deadline_s
        req: Any = M.MAVLink_mission_request_list_message(self.target, 1, 2)
        m.mav.send(req)
        count: int | None = None
        got: list[RallyPoint] = []
        while time.monotonic() < deadline:
            msg = m.recv_match(type=["MISSION_COUNT", "MISSION_ITEM_INT"], blocking=True,
                               timeout=RESEND_S)
            if msg is None:
                m.mav.send(req)
                continue
            if msg.get_type() == "MISSION_COUNT" and count is None:
                count = int(msg.count)
            elif (msg.get_type() == "MISSION_ITEM_INT" and count is not None
                  and int(msg.seq) == len(got)):
                got.append(RallyPoint(msg.x * 1e-7, msg.y * 1e-7, float(msg.z), int(msg.frame)))
            else:
                continue
            if count is not None and len(got) == count:
                m.mav.send(M.MAVLink_mission_ack_message(self.target, 1, 0, 2))
                return tuple(got)
            req = M.MAVLink_mission_request_int_message(self.target, 1, len(got), 2)
            m.mav.send(req)
        raise SystemExit("pymavlink: download never completed")

    def close(self) -> None:
        self.m.close()


class TimedIO(VehicleRallyIO):
    """The same transfers, with the time spent in each kind kept apart."""

    upload_s = 0.0
    download_s = 0.0

    async def upload(self, points: Sequence[RallyPoint]) -> None:
        t0 = time.perf_counter()
        try:
            await super().upload(points)
        finally:
            self.upload_s += time.perf_counter() - t0

    async def download(self) -> tuple[RallyPoint, ...]:
        t0 = time.perf_counter()
        try:
            return await super().download()
        finally:
            self.download_s += time.perf_counter() - t0


UPLOADS: list[float] = []  # rtlctl's MissionRaw upload alone, per counted run
VERIFIES: list[float] = []  # its read-back alone


async def rtlctl_block(url: str, runs: int, sets: tuple[tuple[RallyPoint, ...], ...],
                       turn: int) -> tuple[list[float], list[float], int, int]:
    times, totals, failures = [], [], 0
    async with connect(url, 20.0) as vehicle:
        io = TimedIO(vehicle, 60.0)
        for i in range(runs + 1):
            points = sets[turn % 2]
            turn += 1
            t0 = time.perf_counter()
            previous = await io.download()
            t1 = time.perf_counter()
            io.upload_s = io.download_s = 0.0
            report = await execute(io, points, previous)
            t2 = time.perf_counter()
            if not report.ok:
                failures += 1
                print(f"    rtlctl: {report.result.value}: {report.message}", file=sys.stderr)
            elif i > 0:
                times.append(t2 - t1)
                totals.append(t2 - t0)
                UPLOADS.append(io.upload_s)
                VERIFIES.append(io.download_s)
        print(f"    rtlctl transfers started again after a MAVSDK timeout: {io.retries}; "
              f"uploads found complete by the probe: {io.acked_by_probe}", file=sys.stderr)
    return times, totals, turn, failures


def start_sim(ports: list[int], latency_ms: float, loss: float, seed: int
              ) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "rtlctl", "sim", "--speedup", "1", "--latency", f"{latency_ms:g}",
            "--loss", f"{loss:g}", "--seed", str(seed)]
    for p in ports:
        args += ["--gcs-port", str(p)]
    return subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--runs", type=int, default=8, help="counted uploads per side (default 8)")
    ap.add_argument("--blocks", type=int, default=2, help="turns each side takes (default 2)")
    ap.add_argument("--points", type=int, default=10)
    ap.add_argument("--latency", type=float, default=100.0, help="one-way latency, ms")
    ap.add_argument("--loss", type=float, default=0.2, help="loss per direction, 0..1")
    ap.add_argument("--seed", type=int, default=7)
    opts = ap.parse_args()
    sets = point_sets(opts.points)
    p_rtl, p_plain = free_port(), free_port()
    sim = start_sim([p_rtl, p_plain], opts.latency, opts.loss, opts.seed)
    rtl: list[float] = []
    rtl_total: list[float] = []
    plain_times: list[float] = []
    plain_verified: list[float] = []  # pymavlink upload + its own read-back
    failures, turn = 0, 0
    try:
        time.sleep(1.0)
        plain = PlainUpload(p_plain)
        try:
            for b in range(opts.blocks):
                n = opts.runs // opts.blocks + (1 if b < opts.runs % opts.blocks else 0)
                t, tt, turn, f = asyncio.run(rtlctl_block(f"udpin://127.0.0.1:{p_rtl}", n, sets,
                                                          turn))
                rtl += t
                rtl_total += tt
                failures += f
                time.sleep(SETTLE_S)
                for _ in range(n):
                    points = sets[turn % 2]
                    turn += 1
                    t0 = time.perf_counter()
                    plain_times.append(plain.upload(points))
                    back = plain.download()
                    plain_verified.append(time.perf_counter() - t0)
                    if mismatch(points, back) is not None:
                        raise SystemExit("pymavlink: read-back differs")
                time.sleep(SETTLE_S)
                print(f"  block {b + 1}/{opts.blocks} done", file=sys.stderr, flush=True)
        finally:
            plain.close()
    finally:
        sim.terminate()
        try:
            sim.wait(5)
        except subprocess.TimeoutExpired:
            sim.kill()
    r, rt, s = (statistics.median(rtl), statistics.median(rtl_total),
                statistics.median(plain_times))
    sv = statistics.median(plain_verified)
    print()
    print(f"Upload of {opts.points} rally points, {opts.latency:g} ms one-way latency, "
          f"{opts.loss:.0%} loss per direction, seed {opts.seed} (median s, connected part)")
    print(f"{'rtlctl (upload+verify)':>24} {'rtlctl+old':>11} {'pymavlink upload':>17} "
          f"{'ratio':>6} {'runs':>5} {'rtlctl failures':>16}")
    print(f"{r:>24.2f} {rt:>11.2f} {s:>17.2f} {r / s:>6.2f} {len(rtl):>5} {failures:>16}")
    print(f"pymavlink upload + read-back (same work as rtlctl's): {sv:.2f} s; ratio "
          f"{r / sv:.2f}")
    print(f"rtlctl: MissionRaw upload {statistics.median(UPLOADS):.2f} s + read-back "
          f"{statistics.median(VERIFIES):.2f} s (medians)")
    print(f"rtlctl min/max {min(rtl):.2f}/{max(rtl):.2f} s; pymavlink min/max "
          f"{min(plain_times):.2f}/{max(plain_times):.2f} s")
    print("ratio = rtlctl (upload + full read-back) / pymavlink (upload until ACK, no read-back)")


if __name__ == "__main__":
    main()
