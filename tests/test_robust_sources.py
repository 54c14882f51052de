"""Issue 20 §6: a faster clock is not a second vehicle, one vehicle heard over two routes is one
vehicle, two vehicles on one id are refused — through the real `python -m rtlctl`.

The PX4-like sim at --speedup 4 --heartbeat-hz 4 is what the real SITL does at
PX4_SIM_SPEED_FACTOR 4 (shared/sitl/README.md: HEARTBEAT N times a second, boot clock N times
faster). Two links into one port (`--gcs-port P --gcs-port P`) are a router that forwards
every message of one vehicle twice (redundant radios).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rtlctl.base.duplicates import SourceWatch
from tests.conftest import REPO, SimFactory
from tests.ports import free_udp_port

pytestmark = pytest.mark.timeout(240)


def rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, cwd=str(REPO), stdin=subprocess.DEVNULL, timeout=180)


def _ok(proc: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stderr


def test_a_sitl_at_speed_factor_4_is_one_vehicle(sim_factory: SimFactory) -> None:
    sim = sim_factory(speedup=4, extra_args=["--heartbeat-hz", "4"])
    for _ in range(3):  # the verdict must not depend on where in the heartbeat cycle it starts
        status = rtlctl("status", "--json", "--connect", sim.connect_url)
        _ok(status)
    _ok(rtlctl("set-params", "--return-alt", "47", "--yes", "--connect", sim.connect_url))
    assert sim.param("RTL_RETURN_ALT") == 47
    _ok(rtlctl("plan", "--connect", sim.connect_url))


def test_one_vehicle_heard_over_two_routes_is_deduplicated_and_works(
        sim_factory: SimFactory) -> None:
    port = free_udp_port()
    sim = sim_factory(gcs_ports=[port, port], speedup=5)  # every message arrives twice
    status = rtlctl("status", "--json", "--connect", sim.connect_url)
    _ok(status)
    doc = json.loads(status.stdout)
    assert (doc[0] if isinstance(doc, list) else doc)["vehicle"]["sysid"] == 1
    _ok(rtlctl("set-params", "--return-alt", "52", "--descend-alt", "11", "--yes",
               "--connect", sim.connect_url))
    assert sim.param("RTL_RETURN_ALT") == 52 and sim.param("RTL_DESCEND_ALT") == 11


def test_two_sims_on_one_id_are_still_refused(sim_factory: SimFactory) -> None:
    port = free_udp_port()
    sims = [sim_factory(gcs_ports=[port], speedup=4, extra_args=["--heartbeat-hz", "4"])
            for _ in range(2)]
    proc = rtlctl("status", "--connect", f"udpin://127.0.0.1:{port}", "--timeout", "5")
    assert proc.returncode == 3, proc.stderr
    assert "two sources claim system id 1" in proc.stderr
    # the evidence in words: the sequence counters (or, undecided, the boot clock)
    assert "two separate MAVLink sequence counters" in proc.stderr or "boot clock" in proc.stderr
    assert all(not [ln for ln in s.log_lines() if ln.startswith("param_set")] for s in sims)


# ---------------------------------------------------------------- the pure rule


def _feed(watch: SourceWatch, clock_ms: list[int], wall_s: list[float],
          payloads: list[str] | None = None) -> None:
    for i, (t, w) in enumerate(zip(clock_ms, wall_s, strict=True)):
        watch.clock_sample("ATTITUDE", t, payloads[i] if payloads else f"p{t}", w)


def test_fast_clock_with_fast_heartbeats_is_one_source() -> None:
    watch = SourceWatch(1)
    _feed(watch, [400 * k for k in range(12)], [0.1 * k for k in range(12)])  # 4x clock
    for k in range(5):
        watch.heartbeat(0.25 * k)
    assert watch.clock_speed() == pytest.approx(4.0, rel=0.05)
    assert watch.cause() is None


def test_real_time_clock_with_four_heartbeats_a_second_is_two_sources() -> None:
    watch = SourceWatch(1)
    _feed(watch, [100 * k for k in range(12)], [0.1 * k for k in range(12)])
    for k in range(5):
        watch.heartbeat(0.25 * k)
    assert watch.cause() is not None


def test_copies_of_one_clock_over_two_routes_are_one_source() -> None:
    watch = SourceWatch(1)
    times = [100 * k for k in range(10)]
    # route B is 150 ms late: copies arrive after newer messages of route A
    arrivals = sorted([(0.1 * k, t) for k, t in enumerate(times)]
                      + [(0.1 * k + 0.15, t) for k, t in enumerate(times)])
    for w, t in arrivals:
        watch.clock_sample("ATTITUDE", t, f"att{t}", w)
    for k in range(3):
        watch.heartbeat(k * 1.0)
        watch.heartbeat(k * 1.0 + 0.15)
    assert watch.copies() >= 2
    assert watch.cause() is None


def test_two_interleaved_clocks_are_two_sources_even_with_copies() -> None:
    watch = SourceWatch(1)
    a = [(0.1 * k, 5000 + 100 * k) for k in range(10)]
    b = [(0.1 * k + 0.05, 100 * k) for k in range(10)]
    for w, t in sorted(a + b):
        watch.clock_sample("ATTITUDE", t, f"x{t}", w)
        watch.clock_sample("ATTITUDE", t, f"x{t}", w + 0.001)  # and each heard twice
    assert watch.cause() is not None


@pytest.mark.flight
def test_a_return_watched_over_two_routes_lands_exit_0(sim_factory: SimFactory) -> None:
    port = free_udp_port()
    sim = sim_factory(gcs_ports=[port, port], start=(100, 20, 15), speedup=15)
    proc = rtlctl("return", "--watch", "--yes", "--json", "--connect", sim.connect_url)
    _ok(proc)
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["event"] == "summary" and summary["exit_code"] == 0
    state = sim.state()
    assert state["landed"] and state["distance_to_home"] < 3.0, state
