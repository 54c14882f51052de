"""Return latency, whole process: command start → the vehicle's mode change (issue 17).

`rtlctl return --yes` against a minimal MAVSDK script (connect, first_autopilot,
action.return_to_launch) and a minimal pymavlink script (heartbeat, DO_SET_MODE, ack), shuffled
rounds in one run, against `rtlctl sim` at speedup 1. The clock stops at the sim's own mode-change
log line ("mode AUTO.RTL" / "mode RTL"), read from its stdout as it is printed; between rounds
the sim's `sticks` hook takes the vehicle out of Return again (POSCTL / LOITER).

    python bench/return_latency.py [--runs 10] [--autopilot px4|ardupilot]
        [--stream onboard|normal] [--latency MS --loss P] [--fleet N] [--watch]

--fleet N: `rtlctl return --yes --all` on N vehicles against the same command on one vehicle
(the last vehicle's mode change counts). --watch: `rtlctl return --yes --watch --json`, and the
time from the mode change to the first dashboard record. Each client starts after a random
pause (seeded), so no client is lucky with the heartbeat's phase. Figures: medians and the
ratio to the MAVSDK script's median (targets: ≤ 1.2, ≤ 1.5 on the lossy link).
"""

from __future__ import annotations

import argparse
import os
import queue
import random
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODE_RE = re.compile(r"^(@(\d+) )?mode (AUTO\.RTL|RTL)$")
LEFT_RE = re.compile(r"^(@(\d+) )?mode (POSCTL|LOITER|AUTO\.LOITER)$")

MAVSDK_SCRIPT = r'''
import asyncio, os, sys
import mavsdk
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync

async def main():
    mavsdk.log_subscribe(lambda *a: True)
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.add_any_connection(sys.argv[1])
    system = await m.first_autopilot(timeout_s=10)
    await ActionAsync(system).return_to_launch()
    os._exit(0)  # no teardown: the clock stopped at the vehicle already

asyncio.run(main())
'''

PYMAVLINK_SCRIPT = r'''
import sys
from pymavlink import mavutil

port, ardupilot = sys.argv[1], sys.argv[2] == "1"
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245,
                               source_component=190)
m.wait_heartbeat(timeout=10)
mode = (1, 6, 0) if ardupilot else (1, 4, 5)  # RTL: ArduCopter mode 6; PX4 AUTO (4) . RTL (5)
for _ in range(5):
    m.mav.command_long_send(m.target_system, 1, 176, 0, *mode, 0, 0, 0, 0)
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
    if ack is not None and ack.command == 176:
        break
'''


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Sim:
    """`rtlctl sim` with its log lines time-stamped as they arrive."""

    def __init__(self, args: list[str]) -> None:
        self.port = _free_port()
        self.url = f"udpin://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rtlctl", "sim", "--gcs-port", str(self.port), *args],
            cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
            text=True, bufsize=1, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.ardupilot = "ardupilot" in args
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put((time.perf_counter(), line.rstrip("\n")))

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def drain(self) -> None:
        while not self.lines.empty():
            self.lines.get_nowait()

    def wait(self, regex: re.Pattern[str], count: int = 1, timeout_s: float = 60.0) -> float:
        """When the `count`-th line matching `regex` arrived (perf_counter)."""
        deadline = time.perf_counter() + timeout_s
        seen: set[str] = set()
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                raise SystemExit(f"sim: no {regex.pattern!r} line within {timeout_s:g} s")
            try:
                t, line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            m = regex.match(line)
            if m:
                seen.add((m.group(2) if m.re.groups >= 2 else None) or "1")
                if len(seen) >= count:
                    return t

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=20)


def _set_loiter(port: int) -> None:
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245,
                                   source_component=190)
    try:
        m.wait_heartbeat(timeout=10)
        for _ in range(5):
            m.mav.command_long_send(m.target_system, 1, 176, 0, 1, 5, 0, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
            if ack is not None and ack.command == 176:
                return
    finally:
        m.close()


def _start_client(argv: list[str]) -> tuple[float, subprocess.Popen[str]]:
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return t0, proc


def _first_record_s(proc: subprocess.Popen[str]) -> float | None:
    """perf_counter of the first JSON line on the client's stdout (the first dashboard frame)."""
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("{"):
            return time.perf_counter()
    return None


def round_trip(sim: Sim, argv: list[str], vehicles: int, watch: bool) -> tuple[float, float | None]:
    """Seconds from start to the (last) mode change; and with `watch`, mode change → first
    dashboard record."""
    sim.drain()
    t0, proc = _start_client(argv)
    frame: list[float | None] = [None]
    reader = None
    if watch:
        reader = threading.Thread(target=lambda: frame.__setitem__(0, _first_record_s(proc)))
        reader.start()
    t_mode = sim.wait(MODE_RE, vehicles)
    if watch:
        assert reader is not None
        reader.join(timeout=60)
        proc.kill()
    try:
        proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
    if sim.ardupilot:  # ArduCopter ignores the sticks in RTL: a ground station's LOITER
        _set_loiter(sim.port)
    else:
        sim.send("@* sticks" if vehicles > 1 else "sticks")
    sim.wait(LEFT_RE, vehicles, 30)
    first = frame[0]
    return t_mode - t0, (None if first is None else first - t_mode)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    ap.add_argument("--stream", choices=("onboard", "normal"), default=None)
    ap.add_argument("--latency", type=float, default=0.0, help="one-way, ms")
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--fleet", type=int, default=0)
    ap.add_argument("--watch", action="store_true")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    sim_args = ["--start", "300,0,30", "--autopilot", args.autopilot]
    if args.stream:
        sim_args += ["--stream", args.stream]
    if args.latency or args.loss:
        sim_args += ["--latency", f"{args.latency:g}", "--loss", f"{args.loss:g}"]
    if args.fleet:
        sim_args += ["--fleet", str(args.fleet)]
    sim = Sim(sim_args)
    ardupilot = "1" if args.autopilot == "ardupilot" else "0"
    samples: dict[str, list[float]] = {}
    frames: list[float] = []
    try:
        sim.wait(re.compile(r"^rtlctl sim: "), 1, 60)
        time.sleep(1.0)
        with tempfile.TemporaryDirectory() as tmp:
            mavsdk_py, pymav_py = Path(tmp) / "minimal_mavsdk.py", Path(tmp) / "minimal_pymav.py"
            mavsdk_py.write_text(MAVSDK_SCRIPT)
            pymav_py.write_text(PYMAVLINK_SCRIPT)
            ret = ["-m", "rtlctl", "return", "--yes", "-c", sim.url]
            clients: dict[str, tuple[list[str], int]] = {}
            if args.fleet:
                clients["rtlctl return (one)"] = ([*ret, "--sysid", "1"], 1)
                clients[f"rtlctl return --all ({args.fleet})"] = ([*ret, "--all"], args.fleet)
            else:
                clients["minimal MAVSDK"] = ([str(mavsdk_py), sim.url], 1)
                clients["minimal pymavlink"] = ([str(pymav_py), str(sim.port), ardupilot], 1)
                watch_args = ["--watch", "--json"] if args.watch else []
                clients["rtlctl return --yes"] = ([*ret, *watch_args], 1)
            for i in range(args.runs + 1):  # the first round warms caches and is dropped
                order = list(clients)
                rng.shuffle(order)
                for name in order:
                    argv, n = clients[name]
                    time.sleep(rng.random())  # a random heartbeat phase for every client
                    is_watch = args.watch and name.startswith("rtlctl return --yes")
                    elapsed, frame = round_trip(sim, argv, n, is_watch)
                    if i:
                        samples.setdefault(name, []).append(elapsed)
                        if frame is not None:
                            frames.append(frame)
    finally:
        sim.stop()
    base_name = "rtlctl return (one)" if args.fleet else "minimal MAVSDK"
    base = statistics.median(samples[base_name])
    print(f"sim: {' '.join(sim_args)}; {args.runs} shuffled rounds")
    for name, values in samples.items():
        med = statistics.median(values)
        print(f"{name:28s} median {med:5.2f} s  (min {min(values):.2f}, max {max(values):.2f})"
              f"  ratio {med / base:4.2f}")
    if frames:
        print(f"first dashboard record after the mode change: median "
              f"{statistics.median(frames):.2f} s (max {max(frames):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
