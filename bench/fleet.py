"""Fleet benchmarks against `rtlctl sim --fleet N`, one section per subcommand.

    python bench/fleet.py set-params [--runs N] [--vehicles 20] [--latency MS ...]
    python bench/fleet.py sim [--vehicles N ...] [--seconds S]
    python bench/fleet.py watch [--vehicles N ...] [--seconds S] [--rounds R]
    python bench/fleet.py all            # every section

Sections register in SECTIONS (name → function(args) returning result lines), so another
section (the watch cost per vehicle) is one function and one entry.

set-params: `set-params --all` for 20 vehicles against 1. Two sims run the whole time (a fleet
of 20 and a fleet of 1, each on its own port), so both sides see the same machine load, and the
two sides take turns in blocks. Timed twice:
- upload: the connected part — the workflow `set-params --all` runs after discovery
  (rtlctl.params.fleet.run_set_params_fleet: read, plan, upload, verify on every vehicle at once),
  writing the seven Return parameters with values that alternate, so every run changes them all;
  the first run of each block warms up and is not counted;
- command: the whole `python -m rtlctl set-params --set ... --all --yes` process (interpreter
  start, the 1.1 s discovery window, the upload, shutdown).
Target: 20 vehicles ≤ 2× one vehicle (the uploads run concurrently). On loopback the upload
is CPU-bound (rtlctl's CPU per vehicle is reported beside it); at 50 ms one-way, like a radio
link, it is bound by round trips, which the concurrent uploads share.

sim: CPU of `rtlctl sim --fleet N` for 1, 5 and 20 hovering vehicles.

watch: rtlctl's CPU per vehicle-minute watching 1, 5 and 20 vehicles return (`watch --all`:
each vehicle's watch loop, one fleet table) against bare MAVSDK position subscriptions at the
same rate (bench/fleet_watch.py).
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
from collections.abc import Callable, Sequence
from pathlib import Path

from rtlctl.base.selection import Selection
from rtlctl.params.fleet import PlannedChange, run_set_params_fleet
from rtlctl.params.session import SetRequest
from rtlctl.vehicle import connect_fleet

REPO = Path(__file__).resolve().parents[1]
PROFILES: tuple[dict[str, float], dict[str, float]] = (
    {"RTL_RETURN_ALT": 40, "RTL_DESCEND_ALT": 15, "RTL_LAND_DELAY": 2, "RTL_MIN_DIST": 10,
     "RTL_CONE_ANG": 45, "COM_RC_OVERRIDE": 1, "NAV_LOITER_RAD": 80},
    {"RTL_RETURN_ALT": 55, "RTL_DESCEND_ALT": 20, "RTL_LAND_DELAY": 3, "RTL_MIN_DIST": 12,
     "RTL_CONE_ANG": 25, "COM_RC_OVERRIDE": 3, "NAV_LOITER_RAD": 90},
)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_fleet_sim(port: int, vehicles: int, latency_ms: float = 0) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "sim", "--fleet", str(vehicles), "--gcs-port", str(port),
         "--latency", f"{latency_ms:g}"],
        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO,
    )
    time.sleep(1.0)
    return proc


def stop(proc: subprocess.Popen[bytes]) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def _sets(profile: dict[str, float]) -> list[str]:
    return [f"{name}={value:g}" for name, value in profile.items()]


async def upload_block(
    url: str, n_expected: int, runs: int, turn: int
) -> tuple[list[float], list[float]]:
    """`runs` timed fleet uploads on one connection (after one warm-up): wall and CPU s."""
    times, cpu = [], []
    async with connect_fleet(url, 10.0, Selection(all=True)) as fleet:
        assert len(fleet) == n_expected, f"{len(fleet)} vehicles on {url}, wanted {n_expected}"
        for i in range(runs + 1):
            req = SetRequest(sets=_sets(PROFILES[(turn + i) % 2]), timeout_s=10.0)
            t0, c0 = time.perf_counter(), time.process_time()
            results = await run_set_params_fleet(req, fleet.vehicles, _confirm_yes)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            bad = [r.sysid for r in results if r.report is None or not r.report.ok]
            assert not bad, f"vehicles {bad} did not apply"
            if i > 0:
                times.append(dt)
                cpu.append(dc)
    return times, cpu


async def _confirm_yes(_planned: Sequence[PlannedChange]) -> bool:
    return True


def command_once(url: str, profile: dict[str, float]) -> float:
    t0 = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "set-params",
         *[arg for s in _sets(profile) for arg in ("--set", s)], "--all", "--yes",
         "--connect", url],
        capture_output=True, text=True, cwd=REPO, timeout=120,
    )
    dt = time.perf_counter() - t0
    assert result.returncode == 0, result.stderr
    return dt


def _set_params_cell(args: argparse.Namespace, latency_ms: float) -> list[str]:
    n = args.vehicles
    ports = {1: free_port(), n: free_port()}
    sims = {k: start_fleet_sim(p, k, latency_ms) for k, p in ports.items()}
    try:
        urls = {k: f"udpin://127.0.0.1:{p}" for k, p in ports.items()}
        upload: dict[int, list[float]] = {1: [], n: []}
        cpu: dict[int, list[float]] = {1: [], n: []}
        for block in range(args.blocks):
            for k in (1, n) if block % 2 == 0 else (n, 1):
                wall, used = asyncio.run(upload_block(urls[k], k, args.runs, block))
                upload[k] += wall
                cpu[k] += used
        command: dict[int, list[float]] = {1: [], n: []}
        for i in range(args.commands):
            for k in (1, n) if i % 2 == 0 else (n, 1):
                command[k].append(command_once(urls[k], PROFILES[i % 2]))
    finally:
        for proc in sims.values():
            stop(proc)

    def med_ms(xs: list[float]) -> float:
        return statistics.median(xs) * 1000

    up1, upn = med_ms(upload[1]), med_ms(upload[n])
    cpu1, cpun = med_ms(cpu[1]), med_ms(cpu[n])
    lines = [
        f"latency {latency_ms:g} ms one-way: upload 1 vehicle {up1:.1f} ms, {n} vehicles "
        f"{upn:.1f} ms, ratio {upn / up1:.2f} (target <= 2); rtlctl CPU per upload "
        f"{cpu1:.1f} ms vs {cpun:.1f} ms ({cpun / n:.1f} ms per vehicle)",
    ]
    if command[1]:
        cmd1, cmdn = med_ms(command[1]), med_ms(command[n])
        lines.append(
            f"latency {latency_ms:g} ms one-way: whole command 1 vehicle {cmd1:.0f} ms, {n} "
            f"vehicles {cmdn:.0f} ms, ratio {cmdn / cmd1:.2f}"
        )
    return lines


def bench_set_params(args: argparse.Namespace) -> list[str]:
    lines = [
        f"set-params --all, seven parameters, {args.blocks} blocks x {args.runs} uploads and "
        f"{args.commands} whole commands per side, medians"
    ]
    for latency_ms in args.latency or [0.0, 50.0]:
        lines += _set_params_cell(args, latency_ms)
    return lines


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_sim(args: argparse.Namespace) -> list[str]:
    """CPU of `rtlctl sim --fleet N` (airborne, hovering, streaming at PX4 rates to a ground
    station port) over a wall-time window: 20 vehicles must fit on one core."""
    lines = [f"sim --fleet N, hovering, {args.seconds:g} s window, speedup {args.speedup:g}"]
    for n in args.vehicles or [1, 5, 20]:
        port = free_port()
        listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        listener.bind(("127.0.0.1", port))  # a ground station port that drains the streams
        listener.setblocking(False)
        proc = subprocess.Popen(
            [sys.executable, "-m", "rtlctl", "sim", "--fleet", str(n), "--gcs-port", str(port),
             "--spread", "ring:100", "--speedup", f"{args.speedup:g}"],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO,
        )
        try:
            time.sleep(2.0)
            c0, t0, received = _cpu_s(proc.pid), time.monotonic(), 0
            while time.monotonic() - t0 < args.seconds:
                try:
                    while True:
                        listener.recv(65535)
                        received += 1
                except BlockingIOError:
                    time.sleep(0.01)
            share = (_cpu_s(proc.pid) - c0) / (time.monotonic() - t0)
        finally:
            stop(proc)
            listener.close()
        lines.append(
            f"  {n:2d} vehicles: {100 * share:5.1f} % of one core ({100 * share / n:.2f} % per "
            f"vehicle), {received / args.seconds / n:.0f} messages/s per vehicle received"
        )
    return lines


def bench_watch(args: argparse.Namespace) -> list[str]:
    """CPU per vehicle-minute of `watch --all` for 1, 5, 20 vehicles (bench/fleet_watch.py)."""
    import fleet_watch

    return fleet_watch.run(args)


SECTIONS: dict[str, Callable[[argparse.Namespace], list[str]]] = {
    "set-params": bench_set_params,
    "sim": bench_sim,
    "watch": bench_watch,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="section", required=True)
    sp = sub.add_parser("set-params", help="set-params --all wall time, N vehicles vs 1")
    sp.add_argument("--vehicles", type=int, default=20)
    sp.add_argument("--runs", type=int, default=5, help="timed uploads per block")
    sp.add_argument("--blocks", type=int, default=4)
    sp.add_argument("--commands", type=int, default=3, help="whole commands per side")
    sp.add_argument("--latency", type=float, action="append",
                    help="one-way link latency in ms (repeatable; default 0 and 50)")
    sm = sub.add_parser("sim", help="CPU of sim --fleet N (1, 5, 20 vehicles)")
    sm.add_argument("--vehicles", type=int, action="append", help="fleet sizes (repeatable)")
    sm.add_argument("--seconds", type=float, default=15.0)
    sm.add_argument("--speedup", type=float, default=1.0)
    sw = sub.add_parser("watch", help="CPU per vehicle-minute watching 1, 5, 20 vehicles")
    sw.add_argument("--vehicles", type=int, action="append", help="fleet sizes (repeatable)")
    sw.add_argument("--seconds", type=float, default=20.0)
    sw.add_argument("--rounds", type=int, default=1)
    sub.add_parser("all", help="every section with its defaults")
    args = ap.parse_args()
    if args.section == "all":
        for name, fn in SECTIONS.items():
            defaults = ap.parse_args([name])
            print(f"== {name}")
            print("\n".join(fn(defaults)))
        return
    print("\n".join(SECTIONS[args.section](args)))


if __name__ == "__main__":
    main()
