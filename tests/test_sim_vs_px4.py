"""`rtlctl sim` against real PX4: each recorded PX4 1.16 SITL flight (tests/data) flown again in
the sim from the same start with the same parameters, and the figures compared (±20 %).

This breaks the circle the other tests cannot: the sim's Return, `plan`, the monitor and the
fallback all share returnlogic, so they agree with each other by construction. The recordings
come from PX4's own navigator and controllers. Figures: tests/flight_metrics.py; printed per
flight with `-s` (sim vs real).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from pymavlink import mavutil

from tests.conftest import SimFactory, SimProcess, wait_until
from tests.datafiles import flight_file
from tests.fallback_support import Recorder
from tests.flight_metrics import (
    Sample,
    multicopter_figures,
    plane_figures,
    px4_samples,
    sim_sample,
    the_return,
    vtol_figures,
)

pytestmark = pytest.mark.flight
SPEEDUP = 10
TOLERANCE = 0.20
RETURN_ALT_M = 45.0  # every recorded flight: RTL_RETURN_ALT 45, the rest at boot values
LOITER_RADIUS_M = 80.0

# flight → (sim vehicle, extra sim options, figures)
FLIGHTS: dict[str, tuple[str, tuple[str, ...], Callable[[list[Sample]], dict[str, float]]]] = {
    "quad": ("mc", (), lambda s: multicopter_figures(s, RETURN_ALT_M)),
    "plane": ("fw", (), lambda s: plane_figures(s, LOITER_RADIUS_M)),
    "vtol": ("vtol", ("--vtol-mode", "fw"), lambda s: vtol_figures(s, RETURN_ALT_M)),
}


def _trigger_return(sim: SimProcess) -> None:
    """DO_SET_MODE AUTO.RTL from a raw GCS link the moment the sim is heard: the sim's physics
    already run, so every wall second before Return is SPEEDUP seconds of drift from the start
    (a MAVSDK connection would take several)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sim.gcs_port}", source_system=245,
                                      source_component=190, dialect="common")
    try:
        assert conn.recv_match(blocking=True, timeout=10) is not None, "the sim sent nothing"
        conn.mav.command_long_send(1, 1, 176, 0, 1, 4, 5, 0, 0, 0, 0)  # PX4 AUTO.RTL
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=10)
        assert ack is not None and ack.command == 176 and ack.result == 0, ack
    finally:
        conn.close()


def _fly(sim: SimProcess, circling: bool) -> list[Sample]:
    """Return triggered as a GCS would; the sim's own state sampled meanwhile."""
    rec = Recorder(sim, period_s=0.02)
    rec.start()
    try:
        _trigger_return(sim)
        t0 = wait_until(lambda: (s := sim.state())["mode"] == "AUTO.RTL" and s["sim_time"], 15,
                        what="Return engaged")
        if circling:  # a plane circles home for ever: watch it for a while
            wait_until(lambda: sim.state()["sim_time"] > t0 + 100, 60, what="circling 100 s")
        else:
            wait_until(lambda: sim.state()["landed"], 60, what="touchdown")
        time.sleep(0.2)
    finally:
        rec.stop()
    return [sim_sample(s) for s in rec.samples]


def _compare(real: dict[str, float], sim: dict[str, float]) -> list[str]:
    off = []
    for name, want in real.items():
        got = sim[name]
        if abs(got - want) > TOLERANCE * abs(want):
            off.append(f"{name}: sim {got:.2f}, PX4 {want:.2f}")
    return off


@pytest.mark.parametrize("flight", list(FLIGHTS))
def test_the_sim_flies_the_return_px4_flew(
    sim_factory: SimFactory, flight: str
) -> None:
    vehicle, extra, figures = FLIGHTS[flight]
    recorded = px4_samples(flight_file(flight))
    start = the_return(recorded)[0]
    sim = sim_factory(vehicle=vehicle, start=(start.n_m, start.e_m, start.up_m),
                      speedup=SPEEDUP, extra_args=extra)
    assert sim.send(f"param RTL_RETURN_ALT {RETURN_ALT_M:g}").startswith(("ok", "param"))
    real = figures(recorded)
    flown = figures(_fly(sim, circling=flight == "plane"))
    table = "\n".join(f"  {name:32s} sim {flown[name]:8.2f}   PX4 {want:8.2f}"
                      for name, want in real.items())
    print(f"\n{flight} (sim vs real PX4 1.16 SITL):\n{table}")
    off = _compare(real, flown)
    assert not off, f"{flight}: the sim is off by more than 20 %: " + "; ".join(off)


