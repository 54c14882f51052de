"""The watch loop: snapshots from the adapter → monitor → dashboard and recorder, until an ending.

The shell around the pure monitor. It owns the clocks and the I/O: it samples the vehicle at a
fixed rate (the latest state, never a backlog), feeds PX4's STATUSTEXT lines in as they arrive,
asks the offboard fallback for its phase when rtlctl is the one flying, and stops on the
monitor's ending, on the fallback's ending, or on Ctrl-C — which stops watching and never
commands the vehicle.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
import time
from collections.abc import AsyncIterator, Callable, Sequence
from typing import Any, Protocol, TextIO

from rich.console import Console
from rich.live import Live

from rtlctl import dashboard
from rtlctl.errors import ExitCode, RtlctlError
from rtlctl.monitor import Monitor, MonitorState, Outcome, Summary
from rtlctl.record import Recorder, sample
from rtlctl.returnlogic import Phase
from rtlctl.snapshot import FlightMode, Snapshot

RATE_HZ = 10.0  # sampling and Live refresh rate (the issue asks for ≥ 5 Hz)
ENGAGE_WAIT_S = 4.0  # PX4 sends HEARTBEAT at 1 Hz: a mode change shows within about a second


class WatchedVehicle(Protocol):
    """What the loop needs from rtlctl.vehicle.Vehicle (a Protocol so tests can pass fakes)."""

    def snapshot(self) -> Snapshot: ...

    def snapshots(self, rate_hz: float) -> AsyncIterator[Snapshot]: ...

    def status_texts(self, *, backlog: bool = False) -> AsyncIterator[str]: ...


class FlyingReturn(Protocol):
    """The offboard fallback as the watch loop sees it (rtlctl.fallback's OffboardReturn)."""

    @property
    def phase(self) -> Phase: ...

    async def run(self) -> object: ...


# --------------------------------------------------------------------------- outputs


class Output(Protocol):
    def start(self, ctx: dashboard.Context) -> None: ...

    def update(self, state: MonitorState) -> None: ...

    def finish(self, summary: Summary) -> None: ...


class LiveOutput:
    """The rich Live dashboard, redrawn in place at every sample (RATE_HZ)."""

    def __init__(self, console: Console | None = None) -> None:
        self.console = console or Console()
        self._live: Live | None = None
        self._ctx: dashboard.Context | None = None

    def start(self, ctx: dashboard.Context) -> None:
        self._ctx = ctx
        # Refreshed by update(), not by rich's own thread: one renderer, in step with the data.
        self._live = Live(
            console=self.console,
            auto_refresh=False,
            transient=False,
            redirect_stdout=False,
            redirect_stderr=False,
            vertical_overflow="crop",
        )
        self._live.start()

    def update(self, state: MonitorState) -> None:
        if self._live is not None and self._ctx is not None:
            self._live.update(dashboard.render(self._ctx, state), refresh=True)

    def finish(self, summary: Summary) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None
        self.console.print(dashboard.summary_renderable(summary))


class LineOutput:
    """Not a terminal, or --json: a line per phase change, every 5 s, per message; a summary."""

    def __init__(self, *, as_json: bool, stream: TextIO | None = None) -> None:
        self.as_json = as_json
        self.stream = stream or sys.stdout
        self._emitter = dashboard.LineEmitter(as_json=as_json)

    def _write(self, lines: Sequence[str]) -> None:
        if lines:
            self.stream.write("".join(line + "\n" for line in lines))
            self.stream.flush()

    def start(self, ctx: dashboard.Context) -> None:
        if self.as_json:
            self._write([dashboard._json(dashboard.plan_record(ctx))])
        else:
            self._write(dashboard.plan_lines(ctx))

    def update(self, state: MonitorState) -> None:
        self._write(self._emitter.lines(state))

    def finish(self, summary: Summary) -> None:
        if self.as_json:
            self._write([dashboard._json(dashboard.summary_record(summary))])
        else:
            self._write(dashboard.summary_lines(summary))


def choose_output(as_json: bool, console: Console | None = None) -> Output:
    if as_json or not (console or Console()).is_terminal:
        return LineOutput(as_json=as_json)
    return LiveOutput(console)


# --------------------------------------------------------------------------- Ctrl-C


@contextlib.contextmanager
def interrupt_event() -> Any:
    """Ctrl-C sets an event instead of raising, so watching ends with a summary and exit 130.

    Only possible on the main thread's loop; elsewhere KeyboardInterrupt keeps its usual path
    (run_command turns it into exit 130 with the same message).
    """
    event = asyncio.Event()
    loop = asyncio.get_running_loop()
    installed = False
    with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
        loop.add_signal_handler(signal.SIGINT, event.set)
        installed = True
    try:
        yield event
    finally:
        if installed:
            loop.remove_signal_handler(signal.SIGINT)


INTERRUPTED_NATIVE = (
    "stopped watching (Ctrl-C); the vehicle continues its return on its own — rtlctl sent "
    "nothing; `rtlctl watch` attaches again"
)
INTERRUPTED_FALLBACK = (
    "stopped (Ctrl-C): rtlctl no longer flies the return; the fallback handed the vehicle to "
    "Hold — take control or trigger Return"
)


# --------------------------------------------------------------------------- the loop


async def _pump_texts(
    vehicle: WatchedVehicle, monitor: Monitor, clock: Callable[[], float]
) -> None:
    async for text in vehicle.status_texts():
        monitor.add_text(text, clock())


def _fallback_outcome(task: asyncio.Task[object], phase: Phase) -> Outcome:
    """The fallback's own ending: its error (exit 4–7), or its result's message (exit 0)."""
    exc = task.exception()
    if isinstance(exc, RtlctlError):
        return Outcome(exc.exit_code, exc.message)
    if exc is not None:
        return Outcome(ExitCode.MODE_CHANGED, f"the offboard fallback failed: {exc!r}")
    message = getattr(task.result(), "message", "")
    return Outcome(ExitCode.OK, message or f"the fallback completed the return ({phase.value})")


def _drain_events(fallback: Any, seen: int, monitor: Monitor, now_s: float) -> int:
    """Show the fallback's new events (a growing list of strings, "FALLBACK: ...") as messages."""
    events = getattr(fallback, "events", None)
    if events is None:
        return seen
    items = list(events)
    for text in items[seen:]:
        monitor.add_text(str(text), now_s)
    return len(items)


async def watch(
    vehicle: WatchedVehicle,
    monitor: Monitor,
    ctx: dashboard.Context,
    output: Output,
    *,
    recorder: Recorder | None = None,
    fallback: FlyingReturn | None = None,
    rate_hz: float = RATE_HZ,
    stop: asyncio.Event | None = None,
) -> Summary:
    """Watch until an ending; returns the summary (its outcome carries the exit code)."""
    texts = asyncio.create_task(_pump_texts(vehicle, monitor, time.monotonic))
    flying: asyncio.Task[object] | None = None
    if fallback is not None:
        flying = asyncio.create_task(fallback.run())
    home = monitor.config.home
    planned = monitor.plan.return_alt_m
    events_seen = 0
    output.start(ctx)
    stream = vehicle.snapshots(rate_hz)
    try:
        async for snap in stream:
            external = fallback.phase if fallback is not None else None
            if fallback is not None:
                events_seen = _drain_events(fallback, events_seen, monitor, snap.time_s)
            state = monitor.update(snap, external_phase=external)
            if recorder is not None:
                recorder.write(sample(state, home, planned))
            output.update(state)
            if flying is not None and flying.done():
                monitor.end(_fallback_outcome(flying, fallback.phase if fallback else state.phase))
            if stop is not None and stop.is_set():
                reason = INTERRUPTED_FALLBACK if fallback is not None else INTERRUPTED_NATIVE
                monitor.end(Outcome(ExitCode.INTERRUPTED, reason))
            if monitor.outcome is not None:
                break
    finally:
        aclose = getattr(stream, "aclose", None)
        if aclose is not None:
            with contextlib.suppress(Exception):
                await aclose()
        texts.cancel()
        if flying is not None and not flying.done():
            flying.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await flying
        with contextlib.suppress(asyncio.CancelledError):
            await texts
    summary = monitor.summary()
    output.finish(summary)
    return summary


async def wait_for_mode(
    vehicle: WatchedVehicle, modes: frozenset[FlightMode], timeout_s: float
) -> Snapshot | None:
    """The first snapshot whose mode is one of `modes` within `timeout_s`, else None."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while True:
        snap = vehicle.snapshot()
        if snap.flight_mode in modes:
            return snap
        if loop.time() >= deadline:
            return None
        await asyncio.sleep(0.05)
