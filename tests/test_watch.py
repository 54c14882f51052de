"""The watch loop: its plumbing with fakes (fallback seam, Ctrl-C), and against the sim: the Live
dashboard captured with rich's recording console, and `rtlctl watch` attaching to a flight."""

from __future__ import annotations

import asyncio
import io
import json
import subprocess
import sys
from collections.abc import AsyncIterator, Sequence
from pathlib import Path
from typing import cast

import pytest
from rich.console import Console

from rtlctl.base.errors import ExitCode, PilotTookOverError
from rtlctl.base.snapshot import FlightMode, Snapshot
from rtlctl.core.monitor import Monitor, MonitorConfig
from rtlctl.core.returnlogic import Phase, Plan, ReturnParams, Rule, plan_return
from rtlctl.flows.returning import ReturnRequest, run_return
from rtlctl.flows.watch import INTERRUPTED_NATIVE, LineOutput, LiveOutput, watch
from rtlctl.ui.dashboard import FALLBACK_BANNER, Context
from rtlctl.ui.screen import strip_ansi
from rtlctl.vehicle import Vehicle, connect
from tests.conftest import SimFactory
from tests.replay_support import HOME, snap, synthetic_mc_return

REPO = Path(__file__).resolve().parent.parent


class FakeVehicle:
    def __init__(self, snaps: list[Snapshot], texts: Sequence[str] = ()) -> None:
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


def seam(fake: FakeVehicle) -> Vehicle:
    """A fake where the flows take a Vehicle (the one seam): it has what watch() and TextFeed
    use, the snapshots and the STATUSTEXTs, and nothing else."""
    return cast(Vehicle, fake)


def screen_text(console: Console) -> str:
    """What the terminal was sent, without the escape sequences and carriage returns."""
    sent = console.file
    assert isinstance(sent, io.StringIO)  # every console here writes to one
    return strip_ansi(sent.getvalue()).replace("\r", "")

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
    summary = await watch(seam(vehicle), Monitor(MonitorConfig(plan, HOME), 0.0),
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
    summary = await watch(seam(FakeVehicle(snaps)), monitor,
                          Context(plan, "quad", "t", fallback=True),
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
    await watch(seam(FakeVehicle(snaps)), Monitor(MonitorConfig(plan, HOME, fallback=True), 0.0),
                Context(plan, "quad", "t", fallback=True), LiveOutput(console),
                fallback=FakeFallback())
    assert FALLBACK_BANNER in screen_text(console)


async def test_stop_event_ends_with_130_and_says_the_vehicle_continues() -> None:
    plan = _plan()
    stop = asyncio.Event()
    stop.set()
    snaps = list(synthetic_mc_return(plan, north0=100, up0=10))
    summary = await watch(seam(FakeVehicle(snaps)), Monitor(MonitorConfig(plan, HOME), 0.0),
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
    text = screen_text(console)
    assert code == 0
    for field in ("Mode", "RETURN", "Phase", "CLIMB › ", "[RETURN]", "[LAND]", "Altitude",
                  "target 30.0 m", "Home", "ETA", "ground", "vert", "Battery", "GPS", "3D fix",
                  "sats", "Link", "HB ", "loss", "Plan  30.0 m", "PX4 ≥ v1.16", "└home", "◆",
                  "RTL: land at destination", "native PX4 Return", "summary", "landed",
                  "RTL: start return at"):  # said as Return engages, before the watch starts
        assert field in text, field
    frames = ["╭─ rtlctl" + f for f in text.split("╭─ rtlctl")[1:]]
    assert len(frames) > 20  # redrawn at 5 Hz and on every event
    heights = set()
    for frame in frames[:-1]:  # the last is followed by the summary panel
        lines = frame.rstrip("\n").split("\n")
        heights.add(len(lines))
        assert all(len(line) <= 80 for line in lines), lines
    # the spec: a constant height that fits 80×24 (so Live redraws in place)
    assert len(heights) == 1 and max(heights) <= 24, heights


@pytest.mark.flight
async def test_watch_attaches_to_a_return_under_way(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(200, 0, 30), speedup=4)
    # The sim's clock stands still until the watch has attached: a process start on a busy
    # 2-core machine takes seconds, and a watch that came after touchdown waited for ever.
    assert sim.send("pause").startswith("ok")
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        await vehicle.return_to_launch()
    proc = subprocess.Popen([sys.executable, "-m", "rtlctl", "watch", "--json", "--connect",
                             sim.connect_url], cwd=REPO, text=True, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        first = await asyncio.wait_for(asyncio.to_thread(proc.stdout.readline), 120)
        assert sim.send("resume").startswith("ok")
        rest, err = await asyncio.to_thread(proc.communicate, timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    records = [json.loads(x) for x in (first + rest).splitlines()]
    assert proc.returncode == 0, err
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


# --------------------------------------------------------------------------- redraw economy


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _frames(console: Console) -> list[str]:
    return ["╭─ rtlctl" + f for f in screen_text(console).split("╭─ rtlctl")[1:]]


def test_live_redraws_at_5_hz_and_at_once_on_a_phase_change() -> None:
    """Samples at 10 Hz: every second one is drawn; a phase change is drawn without waiting."""
    plan = _plan()
    clock = FakeClock()
    console = Console(record=True, width=80, height=24, force_terminal=True, file=io.StringIO())
    out = LiveOutput(console, clock=clock)
    monitor = Monitor(MonitorConfig(plan, HOME), 0.0)
    out.start(Context(plan, "quad", "t"))
    drawn = []
    phase_changes = 0
    snaps = list(synthetic_mc_return(plan, north0=100, up0=10))[:200]
    for i, s in enumerate(snaps):
        clock.now = i * 0.1
        state = monitor.update(s)
        before = out.frames
        out.update(state)
        drawn.append(out.frames > before)
        if state.phase_changed:
            phase_changes += 1
            assert drawn[-1], f"phase change at sample {i} not drawn at once"
    assert phase_changes >= 1
    # at most every second sample, except the phase changes (drawn at once)
    assert sum(drawn) <= len(snaps) // 2 + phase_changes + 1
    assert sum(drawn) >= len(snaps) // 2 - 1  # and at least 5 Hz while the numbers move


def test_live_skips_a_frame_identical_to_the_last_and_draws_the_last_state() -> None:
    plan = _plan()
    clock = FakeClock()
    console = Console(record=True, width=80, height=24, force_terminal=True, file=io.StringIO())
    out = LiveOutput(console, clock=clock)
    monitor = Monitor(MonitorConfig(plan, HOME), 0.0)
    out.start(Context(plan, "quad", "t"))
    hover = snap(1.0, 50, 0, 30)
    for i in range(10):  # the same sample again and again: one frame
        clock.now = i * 1.0
        out.update(monitor.update(hover))
    assert out.frames == 1
    moved = snap(1.0, 40, 0, 30)
    out.update(monitor.update(moved))  # not due yet (same clock): kept, then drawn on finish
    assert out.frames == 1
    out.finish(monitor.summary())
    assert out.frames == 2
    assert "40 m" in _frames(console)[-1]


async def test_texts_sent_before_watching_starts_are_shown() -> None:
    """PX4 says "RTL: start return ..." as Return engages, before the watch loop starts."""
    plan = _plan()
    vehicle = QueueVehicle(list(synthetic_mc_return(plan, north0=100, up0=10)))
    from rtlctl.flows.watch import TextFeed

    feed = await TextFeed.open(seam(vehicle))
    vehicle.say("RTL: start return at 518 m (30 m above destination)")  # before watch()
    await asyncio.sleep(0)
    out = io.StringIO()
    await watch(seam(vehicle), Monitor(MonitorConfig(plan, HOME), 0.0), Context(plan, "quad", "t"),
                LineOutput(as_json=True, stream=out), feed=feed)
    texts = [json.loads(x).get("text") for x in out.getvalue().splitlines()]
    assert "RTL: start return at 518 m (30 m above destination)" in texts


class QueueVehicle(FakeVehicle):
    """STATUSTEXT as PX4 sends it: only to subscribers listening at the time."""

    def __init__(self, snaps: list[Snapshot]) -> None:
        super().__init__(snaps)
        self.queues: list[asyncio.Queue[str]] = []

    def say(self, text: str) -> None:
        for q in self.queues:
            q.put_nowait(text)

    async def status_texts(self, *, backlog: bool = False) -> AsyncIterator[str]:
        q: asyncio.Queue[str] = asyncio.Queue()
        self.queues.append(q)
        while True:
            yield await q.get()


class RefusingHoldFallback(FakeFallback):
    """Ctrl-C while flying, and the vehicle refuses the Hold the fallback hands it to."""

    stop = asyncio.Event()

    async def run(self) -> None:
        self.stop.set()  # Ctrl-C once the fallback is flying
        try:
            await asyncio.Event().wait()
        except asyncio.CancelledError:
            self.events.append("FALLBACK: Hold refused (DENIED); stopping anyway")
            raise


@pytest.mark.parametrize(("fallback", "words"), [
    (FakeFallback(), ("Hold",)),
    (RefusingHoldFallback(), ("REFUSED Hold", "take control now")),
], ids=["hold", "hold-refused"])
async def test_ctrl_c_during_the_fallback_says_what_the_vehicle_does(
    fallback: FakeFallback, words: tuple[str, ...]
) -> None:
    plan = _plan()
    stop = fallback.stop if isinstance(fallback, RefusingHoldFallback) else asyncio.Event()
    if not isinstance(fallback, RefusingHoldFallback):
        stop.set()
    snaps = [snap(i * 0.01, 100, 0, 10 + i, mode=FlightMode.OFFBOARD) for i in range(50)]
    monitor = Monitor(MonitorConfig(plan, HOME, fallback=True), 0.0)
    summary = await watch(seam(FakeVehicle(snaps)), monitor,
                          Context(plan, "quad", "t", fallback=True),
                          LineOutput(as_json=True, stream=io.StringIO()), fallback=fallback,
                          stop=stop)
    assert summary.outcome.code is ExitCode.INTERRUPTED
    assert all(w in summary.outcome.reason for w in words), summary.outcome.reason
