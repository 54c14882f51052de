"""Whole-process wall time: `rtlctl set-params` (7 Return parameters) and `rtlctl status` against a
minimal pymavlink script (heartbeat, then PARAM_SET → PARAM_VALUE echo per parameter), all
against `rtlctl sim` at speedup 1 (PX4's 1 Hz HEARTBEAT), alternating runs, medians.

    python bench/whole_process.py [--runs 10] [--stream onboard|normal]
    python bench/whole_process.py --sitl [--runs 10]   # against a real PX4 (../shared/sitl)

--stream onboard: the sim streams as PX4's API link does (about 500 messages/s at rest,
px4-reference.md §10), the load a real PX4 puts on every client (issue 17).

`--sitl` runs the same three clients against a real PX4 main SITL (SIH quad, speed factor 1)
on its API link (mode onboard: about 500 messages/s at rest, where the sim sends 44);
COM_RC_OVERRIDE, which PX4 main lacks, is replaced by RTL_TYPE (INT32 as well).

set-params alternates between two profiles so every run really writes all seven values; the
script sends the same seven PARAM_SETs each run (PX4 echoes a set even when nothing changes).
A client that waits for the 1 Hz HEARTBEAT pays a uniformly random 0–1 s for it; each run
therefore starts after a random pause (seeded), so that no client is lucky or unlucky with the
heartbeat's phase run after run (runs of fixed length otherwise lock onto one phase). rtlctl
asks for the HEARTBEAT instead of waiting for it. The ratio of the medians is the figure to
compare (target ≤ 1.2).
"""

from __future__ import annotations

import argparse
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

VALUES_A = {"RTL_RETURN_ALT": 45.0, "RTL_DESCEND_ALT": 25.0, "RTL_LAND_DELAY": 2.0,
            "RTL_MIN_DIST": 12.0, "RTL_CONE_ANG": 45, "COM_RC_OVERRIDE": 1,
            "NAV_LOITER_RAD": 70.0}
VALUES_B = {"RTL_RETURN_ALT": 55.0, "RTL_DESCEND_ALT": 20.0, "RTL_LAND_DELAY": 3.0,
            "RTL_MIN_DIST": 15.0, "RTL_CONE_ANG": 25, "COM_RC_OVERRIDE": 0,
            "NAV_LOITER_RAD": 60.0}
INT32 = {"RTL_CONE_ANG", "COM_RC_OVERRIDE", "RTL_TYPE"}

MINIMAL_SCRIPT = r'''
import struct, sys
from pymavlink import mavutil

port, values = sys.argv[1], dict(a.split("=") for a in sys.argv[2:])
int32 = {"RTL_CONE_ANG", "COM_RC_OVERRIDE", "RTL_TYPE"}
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245,
                               source_component=190)
m.wait_heartbeat(timeout=10)
for name, text in values.items():
    if name in int32:  # PX4 takes INT32 bytewise in the float field
        wire = struct.unpack("<f", struct.pack("<i", int(text)))[0]
        ptype = mavutil.mavlink.MAV_PARAM_TYPE_INT32
    else:
        wire, ptype = float(text), mavutil.mavlink.MAV_PARAM_TYPE_REAL32
    for _attempt in range(5):
        m.mav.param_set_send(m.target_system, 1, name.encode(), wire, ptype)
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        while msg is not None and msg.param_id != name:
            msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if msg is not None:
            break
    else:
        sys.exit(f"no echo for {name}")
'''


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _profile(path: Path, values: dict[str, float]) -> None:
    lines = ["params:"] + [f"  {k}: {v:g}" for k, v in values.items()]
    path.write_text("\n".join(lines) + "\n")


def _run(argv: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=60)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}): {proc.stderr[-500:]}")
    return elapsed


def _sitl_values(values: dict[str, float], rtl_type: int) -> dict[str, float]:
    out = {k: v for k, v in values.items() if k != "COM_RC_OVERRIDE"}
    out["RTL_TYPE"] = rtl_type
    return out


class _Vehicle:
    """`rtlctl sim` at speedup 1, or (--sitl) a real PX4 main SITL quad; stop() ends it."""

    def __init__(self, sitl: bool, work: Path, stream: str | None) -> None:
        self.port = _free_port()
        self._sim: subprocess.Popen[bytes] | None = None
        self._px4 = None
        if sitl:
            sys.path.insert(0, str(ROOT))
            from tests.sitl.autopilots import start_px4

            self._px4 = start_px4(work, "quadx", 1.0)
            self.port = self._px4.api_port
        else:
            self._sim = subprocess.Popen(
                [sys.executable, "-m", "rtlctl", "sim", "--gcs-port", str(self.port),
                 *(["--stream", stream] if stream else [])],
                cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL)
            time.sleep(1.5)

    def stop(self) -> None:
        if self._sim is not None:
            self._sim.terminate()
            self._sim.wait(timeout=10)
        if self._px4 is not None:
            self._px4.stop()


def main() -> int:
    global VALUES_A, VALUES_B  # --sitl swaps the profile values
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stream", choices=("onboard", "normal"), default=None,
                    help="the sim's stream rates (default: the sim's own)")
    ap.add_argument("--sitl", action="store_true",
                    help="against a real PX4 main SITL (../shared/sitl or RTLCTL_SITL_DIR)")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    if args.sitl:
        VALUES_A, VALUES_B = _sitl_values(VALUES_A, 0), _sitl_values(VALUES_B, 1)
    with tempfile.TemporaryDirectory() as tmp:
        vehicle = _Vehicle(args.sitl, Path(tmp), args.stream)
        try:
            samples = _rounds(args.runs, rng, vehicle.port, Path(tmp))
        finally:
            vehicle.stop()
    where = "real PX4 main SITL" if args.sitl else f"sim stream: {args.stream or 'default'}"
    print(f"{where}; {args.runs} rounds")
    _report(samples)
    return 0


def _rounds(runs: int, rng: random.Random, port: int, tmp: Path) -> dict[str, list[float]]:
    url = f"udpin://127.0.0.1:{port}"
    script = Path(tmp) / "minimal_param_set.py"
    script.write_text(MINIMAL_SCRIPT)
    profiles = [Path(tmp) / "a.yaml", Path(tmp) / "b.yaml"]
    _profile(profiles[0], VALUES_A)
    _profile(profiles[1], VALUES_B)
    samples: dict[str, list[float]] = {"minimal pymavlink": [], "rtlctl set-params": [],
                                       "rtlctl status": []}
    for i in range(runs + 1):  # the first round warms caches and is dropped
        values = VALUES_A if i % 2 else VALUES_B
        argvs = {
            "minimal pymavlink": [str(script), str(port),
                                  *(f"{k}={v:g}" for k, v in values.items())],
            "rtlctl set-params": ["-m", "rtlctl", "set-params", str(profiles[i % 2]),
                                  "--yes", "-c", url],
            "rtlctl status": ["-m", "rtlctl", "status", "--json", "-c", url],
        }
        times = {}
        for name, argv in argvs.items():
            time.sleep(rng.random())  # a random heartbeat phase for every client
            times[name] = _run(argv)
        if i:
            for name, t in times.items():
                samples[name].append(t)
    return samples


def _report(samples: dict[str, list[float]]) -> None:
    base = statistics.median(samples["minimal pymavlink"])
    base_mean = statistics.fmean(samples["minimal pymavlink"])
    for name, values_s in samples.items():
        med, mean = statistics.median(values_s), statistics.fmean(values_s)
        print(f"{name:20s} median {med:5.2f} s  mean {mean:5.2f} s  (min {min(values_s):.2f})  "
              f"ratio {med / base:4.2f} (of means {mean / base_mean:4.2f})")


if __name__ == "__main__":
    raise SystemExit(main())
