"""The watch loop: its plumbing with fakes (fallback seam, Ctrl-C), and against the sim: the Live
dashboard captured with rich's recording console, and `rtlctl watch` attaching to a flight."""

from __future__ import annotations

import asyncio
import io
import json
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pytest
from replay_support import HOME, snap, synthetic_mc_return
from rich.console import Console

from rtlctl.dashboard import FALLBACK_BANNER, Context
from rtlctl.errors import ExitCode, PilotTookOverError
from rtlctl.monitor import Monitor, MonitorConfig
from rtlctl.returning import ReturnRequest, run_return
from rtlctl.returnlogic import Phase, Plan, ReturnParams, Rule, plan_return
from rtlctl.snapshot import FlightMode, Snapshot
from rtlctl.vehicle import connect
from rtlctl.watch import INTERRUPTED_NATIVE, LineOutput, LiveOutput, watch

SimFactory = Callable[..., Any]
REPO = Path(__file__).resolve().parent.parent


class FakeVehicle:
    def __init__(self, snaps: list[Snapshot], texts: list[str] = ()) -> None:  # type: ignore[assignment]
        self.snaps = snaps
        self.texts = list(texts)
        self.given = 0

    def snapshot(self) -> Snapshot:
        return self.snaps[min(self.given, len(self.snaps) - 1)]

    async def snapshots(self, rate_hz: float) -> AsyncIterator[Snapshot]:
        for s in self.snaps:
            self.given += 1
            yield s
            await asyncio.sleep(0)

    async def status_texts(self, *, backlog: bool = False) -> AsyncIterator[str]:
        for t in self.texts:
            yield t
        await asyncio.Event().wait()


def _plan() -> Plan:
    values = {"RTL_RETURN_ALT": 30, "RTL_DESCEND_ALT": 10, "RTL_LAND_DELAY": 0, "NAV_ACC_RAD": 2}
    return plan_return(
        distance_m=100, altitude_m=10, rule=Rule.PX4_1_16,
        params=ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(Rule.PX4_1_16)),
    )


async def test_native_watch_ends_landed_with_texts() -> None:
    plan = _plan()
    vehicle = FakeVehicle(list(synthetic_mc_return(plan, north0=100, up0=10)), ["RTL: climb"])
    out = io.StringIO()
    summary = await watch(vehicle, Monitor(MonitorConfig(plan, HOME), 0.0),
                          Context(plan, "quad", "test"), LineOutput(as_json=True, stream=out))
    records = [json.loads(x) for x in out.getvalue().splitlines()]
    assert summary.outcome.code is ExitCode.OK
    assert any(r["event"] == "message" and r["text"] == "RTL: climb" for r in records)


class FakeFallback:
    """Flies CLIMB then RETURN, then the pilot takes over."""

    def __init__(self) -> None:
        self.phase = Phase.CLIMB
        self.events: list[str] = []

    async def run(self) -> None:
        self.events.append("climbing to 30 m")
        await asyncio.sleep(0.01)
        self.phase = Phase.RETURN
        self.events.append("returning at 30 m")
        await asyncio.sleep(0.01)
        raise PilotTookOverError("pilot has control: mode changed to POSCTL")


async def test_fallback_phase_and_ending_come_from_the_fallback() -> None:
    plan = _plan()
    snaps = [snap(i * 0.01, 100, 0, 10 + i, mode=FlightMode.OFFBOARD) for i in range(2000)]
    out = io.StringIO()
    monitor = Monitor(MonitorConfig(plan, HOME, fallback=True), 0.0)
    summary = await watch(FakeVehicle(snaps), monitor, Context(plan, "quad", "t", fallback=True),
                          LineOutput(as_json=True, stream=out), fallback=FakeFallback())
    records = [json.loads(x) for x in out.getvalue().splitlines()]
    assert summary.outcome.code is ExitCode.PILOT_TOOK_OVER
    assert [r["phase"] for r in records if r["event"] == "phase"] == ["CLIMB", "RETURN"]
    assert all(r["fallback"] for r in records if r["event"] in ("phase", "status"))
    assert {"climbing to 30 m", "returning at 30 m"} <= {
        r["text"] for r in records if r["event"] == "message"}
    assert records[0]["fallback"] is True


async def test_fallback_is_marked_on_the_live_dashboard() -> None:
    plan = _plan()
    snaps = [snap(i * 0.01, 100, 0, 10 + i, mode=FlightMode.OFFBOARD) for i in range(2000)]
    console = Console(record=True, width=80, height=24, force_terminal=True, file=io.StringIO())
    await watch(FakeVehicle(snaps), Monitor(MonitorConfig(plan, HOME, fallback=True), 0.0),
                Context(plan, "quad", "t", fallback=True), LiveOutput(console),
                fallback=FakeFallback())
    assert FALLBACK_BANNER in console.export_text()


async def test_stop_event_ends_with_130_and_says_the_vehicle_continues() -> None:
    plan = _plan()
    stop = asyncio.Event()
    stop.set()
    snaps = list(synthetic_mc_return(plan, north0=100, up0=10))
    summary = await watch(FakeVehicle(snaps), Monitor(MonitorConfig(plan, HOME), 0.0),
                          Context(plan, "quad", "t"),
                          LineOutput(as_json=True, stream=io.StringIO()), stop=stop)
    assert summary.outcome.code is ExitCode.INTERRUPTED
    assert summary.outcome.reason == INTERRUPTED_NATIVE and "continues" in INTERRUPTED_NATIVE


# --------------------------------------------------------------------------- against the sim


@pytest.mark.flight
async def test_live_dashboard_captured_during_a_real_return(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(120, 30, 15), speedup=8)
    console = Console(record=True, width=80, height=24, force_terminal=True, file=io.StringIO())
    req = ReturnRequest(connect_url=sim.connect_url, watch=True, yes=True)
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        code = await run_return(req, vehicle, output=LiveOutput(console))
    text = console.export_text()
    assert code == 0
    for field in ("Mode", "RETURN", "Phase", "CLIMB › ", "[RETURN]", "[LAND]", "Altitude",
                  "target 30.0 m", "Home", "ETA", "ground", "vert", "Battery", "GPS", "3D fix",
                  "sats", "Link", "HB ", "loss", "Plan  30.0 m", "PX4 ≥ v1.16", "└home", "◆",
                  "RTL: land at destination", "native PX4 Return", "summary", "landed"):
        assert field in text, field
    frames = ["╭─ rtlctl" + f for f in text.split("╭─ rtlctl")[1:]]
    assert len(frames) > 20  # redrawn at every sample
    for frame in frames[:-1]:  # the last is followed by the summary panel
        lines = frame.rstrip("\n").split("\n")
        assert len(lines) == 22 and all(len(line) <= 80 for line in lines[1:-1])


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], cwd=REPO, capture_output=True,
                          text=True, stdin=subprocess.DEVNULL, timeout=timeout)


@pytest.mark.flight
async def test_watch_attaches_to_a_return_under_way(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(200, 0, 30), speedup=6)
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        await vehicle.return_to_launch()
    result = await asyncio.to_thread(_cli, "watch", "--json", "--connect", sim.connect_url)
    records = [json.loads(x) for x in result.stdout.splitlines()]
    assert result.returncode == 0, result.stderr
    assert records[0]["event"] == "start" and records[0]["attached"] is True
    assert records[-1]["final_phase"] == "LANDED"
    sent = [ln for ln in sim.log_lines() if "DO_SET_MODE" in ln or "RETURN_TO_LAUNCH" in ln]
    assert len(sent) == 1  # the test's own Return; watch sends nothing


@pytest.mark.flight
def test_watch_waits_for_a_return_to_start(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(100, 0, 20), speedup=6)
    proc = subprocess.Popen([sys.executable, "-m", "rtlctl", "watch", "--connect", sim.connect_url],
                            cwd=REPO, text=True, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        assert "waiting for the vehicle to enter Return" in line
        assert sim.send("battery-critical").startswith("ok")  # PX4's failsafe starts Return
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "phase LAND → LANDED" in out and "result: landed" in out
    assert not [ln for ln in sim.log_lines() if "DO_SET_MODE" in ln]
