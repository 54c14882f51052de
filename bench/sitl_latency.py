"""Return latency against a real PX4: from starting `rtlctl return --yes` (a whole process:
connect, pre-checks, trigger) to PX4 engaging Return, against a minimal pymavlink script
(heartbeat, then MAV_CMD_NAV_RETURN_TO_LAUNCH until its ACK), alternating, medians.

    python bench/sitl_latency.py [--runs 8]     # needs ../shared/sitl (or RTLCTL_SITL_DIR)

The vehicle is a PX4 main SITL (SIH quad, speed factor 1) hovering 40 m north of home at 15 m;
both clients talk on its API link (mode onboard, ~500 messages/s). "Engaged" is measured by an
independent observer on the other link: PX4's STATUSTEXT "RTL: start return", which its
navigator sends the moment Return starts (its HEARTBEAT comes only once a second). Between
runs the observer puts the vehicle back on its hover point (DO_REPOSITION, Hold). The ratio of
the medians is the figure; rtlctl's extra is what its pre-checks read before it sends.
"""

from __future__ import annotations

import argparse
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.sitl.autopilots import start_px4  # noqa: E402
from tests.sitl.flying import px4_fly_out, px4_go_to  # noqa: E402
from tests.sitl.gcs import Gcs  # noqa: E402

MINIMAL_SCRIPT = r'''
import sys
from pymavlink import mavutil

m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sys.argv[1]}", source_system=245,
                               source_component=190)
hb = m.wait_heartbeat(timeout=10)
for _attempt in range(10):
    m.mav.command_long_send(hb.get_srcSystem(), 1, 20, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
    while ack is not None and ack.command != 20:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
    if ack is not None:
        sys.exit(0 if ack.result == 0 else f"refused: {ack.result}")
sys.exit("no COMMAND_ACK")
'''
NORTH_M, ALT_M = 40.0, 15.0


def engaged_after(gcs: Gcs, argv: list[str]) -> tuple[float, float]:
    """(seconds to PX4's "RTL: start return", seconds to the process's end) for one client."""
    seen = len(gcs.statustexts)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    engaged: float | None = None
    deadline = time.monotonic() + 60
    while engaged is None and time.monotonic() < deadline:
        if any("RTL: start return" in t for t in gcs.statustexts[seen:]):
            engaged = time.perf_counter() - t0
            break
        time.sleep(0.002)
    _out, err = proc.communicate(timeout=60)
    ended = time.perf_counter() - t0
    if proc.returncode != 0 or engaged is None:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}, engaged {engaged}: {err}")
    return engaged, ended


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    samples: dict[str, list[tuple[float, float]]] = {"minimal pymavlink": [],
                                                     "rtlctl return": []}
    with tempfile.TemporaryDirectory() as tmp:
        px4 = start_px4(Path(tmp), "quadx", 1.0)
        gcs = Gcs(px4.gcs_port, px4.sysid)
        try:
            home = px4_fly_out(gcs, NORTH_M, 0, ALT_M)
            script = Path(tmp) / "minimal_return.py"
            script.write_text(MINIMAL_SCRIPT)
            argvs = {"minimal pymavlink": [str(script), str(px4.api_port)],
                     "rtlctl return": ["-m", "rtlctl", "return", "--yes", "-c",
                                       f"udpin://127.0.0.1:{px4.api_port}"]}
            for i in range(args.runs + 1):  # the first round warms caches and is dropped
                for name, argv in argvs.items():
                    px4_go_to(gcs, home, NORTH_M, 0, ALT_M)
                    time.sleep(rng.random())  # a random heartbeat phase for every client
                    result = engaged_after(gcs, argv)
                    if i:
                        samples[name].append(result)
        finally:
            gcs.close()
            px4.stop()
    base = statistics.median(e for e, _ in samples["minimal pymavlink"])
    for name, values in samples.items():
        engaged = statistics.median(e for e, _ in values)
        ended = statistics.median(x for _, x in values)
        print(f"{name:18s} engaged after {engaged:5.2f} s (median of {len(values)}), process "
              f"ended {ended:5.2f} s; ratio {engaged / base:4.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
