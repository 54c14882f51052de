"""Return latency against a real PX4: from starting `rtlctl return --yes` (a whole process:
connect, pre-checks, trigger) to PX4 engaging Return, against a minimal pymavlink script
(heartbeat, then MAV_CMD_NAV_RETURN_TO_LAUNCH until its ACK), alternating, medians.

    python bench/sitl_latency.py [--runs 8]     # needs ../shared/sitl (or RTLCTL_SITL_DIR)

The vehicle is a PX4 main SITL (SIH quad, speed factor 1) hovering 40 m north of home at 15 m;
both clients talk on its API link (mode onboard, ~500 messages/s), through a UDP relay on
127.0.0.1 that forwards every datagram both ways and watches for PX4's COMMAND_ACK accepting
Return (NAV_RETURN_TO_LAUNCH or DO_SET_MODE): PX4's commander switches to Return as it accepts
(the HEARTBEAT comes once a second, too coarse; PX4 main sends its "RTL: start return" text
only to a link that talks events). "Engaged" is when the relay sees that ACK. Between runs
a ground station on the other link puts the vehicle back on its hover point (DO_REPOSITION).
The ratio of the medians is the figure; rtlctl's extra is what its pre-checks read first.
"""

from __future__ import annotations

import argparse
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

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
RETURN_COMMANDS = (20, 176)  # MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_DO_SET_MODE


class Relay:
    """PX4's API link → `client_port` and back, noting when PX4 says Return started."""

    def __init__(self, client_port: int) -> None:
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.port = int(self.vehicle_side.getsockname()[1])  # PX4_API_PORT
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side.bind(("127.0.0.1", 0))
        self.client = ("127.0.0.1", client_port)
        self.px4: tuple[str, int] | None = None
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.engaged_at: float | None = None
        self._stop = False
        for target in (self._from_px4, self._from_client):
            threading.Thread(target=target, daemon=True).start()

    def _from_px4(self) -> None:
        self.vehicle_side.settimeout(0.2)
        while not self._stop:
            try:
                data, self.px4 = self.vehicle_side.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            self.client_side.sendto(data, self.client)
            if self.engaged_at is None and self._accepts_return(data):
                self.engaged_at = time.perf_counter()

    def _accepts_return(self, data: bytes) -> bool:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:
            return False
        return any(m.get_type() == "COMMAND_ACK" and m.command in RETURN_COMMANDS
                   and m.result == 0 for m in msgs)

    def _from_client(self) -> None:
        self.client_side.settimeout(0.2)
        while not self._stop:
            try:
                data, _addr = self.client_side.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            if self.px4 is not None:
                self.vehicle_side.sendto(data, self.px4)

    def close(self) -> None:
        self._stop = True


def engaged_after(relay: Relay, argv: list[str]) -> tuple[float, float]:
    """(seconds to PX4's "RTL: start return", seconds to the process's end) for one client."""
    relay.engaged_at = None
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _out, err = proc.communicate(timeout=60)
    ended = time.perf_counter() - t0
    deadline = time.monotonic() + 10
    while relay.engaged_at is None and time.monotonic() < deadline:
        time.sleep(0.01)
    engaged = None if relay.engaged_at is None else relay.engaged_at - t0
    if proc.returncode != 0 or engaged is None:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}, engaged {engaged}: {err}")
    return engaged, ended


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    samples: dict[str, list[tuple[float, float]]] = {"minimal pymavlink": [],
                                                     "rtlctl return": []}
    with tempfile.TemporaryDirectory() as tmp:
        client_port = _free_port()
        relay = Relay(client_port)
        px4 = start_px4(Path(tmp), "quadx", 1.0, api_port=relay.port)
        gcs = Gcs(px4.gcs_port, px4.sysid)
        try:
            home = px4_fly_out(gcs, NORTH_M, 0, ALT_M)
            script = Path(tmp) / "minimal_return.py"
            script.write_text(MINIMAL_SCRIPT)
            argvs = {"minimal pymavlink": [str(script), str(client_port)],
                     "rtlctl return": ["-m", "rtlctl", "return", "--yes", "-c",
                                       f"udpin://127.0.0.1:{client_port}"]}
            for i in range(args.runs + 1):  # the first round warms caches and is dropped
                for name, argv in argvs.items():
                    px4_go_to(gcs, home, NORTH_M, 0, ALT_M)
                    time.sleep(rng.random())  # a random heartbeat phase for every client
                    result = engaged_after(relay, argv)
                    if i:
                        samples[name].append(result)
        finally:
            gcs.close()
            px4.stop()
            relay.close()
    base = statistics.median(e for e, _ in samples["minimal pymavlink"])
    for name, values in samples.items():
        engaged = statistics.median(e for e, _ in values)
        ended = statistics.median(x for _, x in values)
        print(f"{name:18s} engaged after {engaged:5.2f} s (median of {len(values)}), process "
              f"ended {ended:5.2f} s; ratio {engaged / base:4.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
