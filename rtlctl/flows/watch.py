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
import gc
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Protocol, TextIO

from rich.console import Console

from rtlctl.base import stopsignals
from rtlctl.base.errors import ExitCode, RtlctlError
from rtlctl.base.interrupts import interrupt_event as interrupt_event
from rtlctl.core.monitor import Monitor, MonitorState, Outcome, Summary
from rtlctl.core.returnlogic import Phase
from rtlctl.flows.textfeed import TextFeed as TextFeed
from rtlctl.ui import dashboard
from rtlctl.ui.record import Recorder, sample
from rtlctl.ui.screen import InPlace

if TYPE_CHECKING:
    from rtlctl.vehicle import Vehicle

RATE_HZ = 10.0  # sampling rate: every sample is monitored and recorded
# Live redraws no more often than this, except on an event (phase, link, warning, message,
# ending): every second sample at RATE_HZ, i.e. 5 Hz (the minimum), with room for a
# late sample so that the rate does not drop to every third one.
RENDER_MIN_INTERVAL_S = 0.15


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
    """The live dashboard, redrawn in place at RENDER_HZ and at once on every event.

    Samples arrive at RATE_HZ (for the recorder and the monitor); redrawing each one would spend
    the watch loop's CPU on frames nobody can read, so a frame is drawn when a phase, the link,
    a warning, a message or the ending changed, else at most every `min_interval_s`, and never
    when it would look the same as the last one. Frames are drawn by rtlctl.ui.screen (no layout
    work per frame), the final summary by rich.
    """

    def __init__(
        self,
        console: Console | None = None,
        *,
        min_interval_s: float = RENDER_MIN_INTERVAL_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.console = console or Console()
        self.min_interval_s = min_interval_s
        self.clock = clock
        self.frames = 0  # frames drawn (the bench and the tests count them)
        self._screen: InPlace | None = None
        self._view: dashboard.LiveView | None = None
        self._drawn_s: float | None = None
        self._events: tuple[object, ...] | None = None
        self._pending: MonitorState | None = None

    def start(self, ctx: dashboard.Context) -> None:
        self._view = dashboard.LiveView(ctx)
        self._screen = InPlace(self.console)

    def update(self, state: MonitorState) -> None:
        if self._screen is None or self._view is None:
            return
        events = (
            state.phase,
            state.link_lost,
            state.texts_total,
            tuple(kind for kind, _ in state.warnings),
            state.outcome,
        )
        now = self.clock()
        due = self._drawn_s is None or now - self._drawn_s >= self.min_interval_s
        if events == self._events and not due:
            self._pending = state
            return
        self._events = events
        self._draw(state, now)

    def _draw(self, state: MonitorState, now: float) -> None:
        assert self._screen is not None and self._view is not None
        self._pending = None
        self._drawn_s = now
        frame = self._view.frame(state)
        if frame is not None:
            self._screen.draw(frame)
            self.frames += 1

    def finish(self, summary: Summary) -> None:
        if self._screen is not None:
            if self._pending is not None:
                self._draw(self._pending, self.clock())  # the last state, not one 0.1 s older
            self._screen.close()
            self._screen = None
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
        self._emitter.plan = ctx.plan
        if self.as_json:
            self._write([dashboard.json_line(dashboard.plan_record(ctx))])
        else:
            self._write(dashboard.plan_lines(ctx))

    def update(self, state: MonitorState) -> None:
        self._write(self._emitter.lines(state))

    def finish(self, summary: Summary) -> None:
        if self.as_json:
            self._write([dashboard.json_line(dashboard.summary_record(summary))])
        else:
            self._write(dashboard.summary_lines(summary))


def choose_output(as_json: bool, console: Console | None = None) -> Output:
    if as_json or not (console or Console()).is_terminal:
        return LineOutput(as_json=as_json)
    return LiveOutput(console)


# --------------------------------------------------------------------------- Ctrl-C


INTERRUPTED_NATIVE = (
    "stopped watching (Ctrl-C); the vehicle continues its return on its own — rtlctl sent "
    "nothing; `rtlctl watch` attaches again"
)
INTERRUPTED_FALLBACK = (
    "stopped (Ctrl-C): rtlctl no longer flies the return; the fallback handed the vehicle to "
    "Hold — take control or trigger Return"
)


# --------------------------------------------------------------------------- the loop


def _fallback_outcome(task: asyncio.Task[object], phase: Phase) -> Outcome:
    """The fallback's own ending: its error (exit 4–7), or its result's message (exit 0)."""
    exc = task.exception()
    if isinstance(exc, RtlctlError):
        return Outcome(exc.exit_code, exc.message)
    if exc is not None:
        return Outcome(ExitCode.MODE_CHANGED, f"the offboard fallback failed: {exc!r}")
    message = getattr(task.result(), "message", "")
    return Outcome(ExitCode.OK, message or f"the fallback completed the return ({phase.value})")


def _interrupted_reason(fallback: FlyingReturn, seen: int) -> str:
    """What Ctrl-C left the vehicle doing, from the events the fallback logged while stopping:
    the final line must not claim Hold when the vehicle refused it."""
    events = [str(e) for e in getattr(fallback, "events", ())][seen:]
    if any("Hold refused" in e for e in events):
        return (
            "stopped (Ctrl-C): rtlctl no longer flies the return and the vehicle REFUSED Hold — "
            "take control now"
        )
    if any("before Offboard engaged" in e for e in events):
        return (
            "stopped (Ctrl-C) before Offboard engaged: the vehicle is as it was — take control "
            "or trigger Return"
        )
    return INTERRUPTED_FALLBACK


def _drain_events(fallback: FlyingReturn, seen: int, monitor: Monitor, now_s: float) -> int:
    """Show the fallback's new events (a growing list of strings, "FALLBACK: ...") as messages."""
    events = getattr(fallback, "events", None)
    if events is None:
        return seen
    items = list(events)
    for text in items[seen:]:
        monitor.add_text(str(text), now_s)
    return len(items)


def settle_heap() -> None:
    """Move everything alive now (the imported modules, MAVSDK's bindings, the plan) out of the
    garbage collector's sight before the long loop starts.

    The loop and MAVSDK's callbacks allocate small objects all the time; every so often that
    triggers a full collection, which walks every object of the process — tens of milliseconds
    each with rich, typer and MAVSDK's bindings loaded, more than the loop itself costs. None of
    those objects will ever be garbage, so they need not be walked (gc.freeze, Python ≥ 3.7).
    """
    gc.freeze()


async def watch(
    vehicle: Vehicle,
    monitor: Monitor,
    ctx: dashboard.Context,
    output: Output,
    *,
    recorder: Recorder | None = None,
    fallback: FlyingReturn | None = None,
    rate_hz: float = RATE_HZ,
    stop: asyncio.Event | None = None,
    feed: TextFeed | None = None,
) -> Summary:
    """Watch until an ending; returns the summary (its outcome carries the exit code).

    `feed`: STATUSTEXT subscribed earlier (before Return was sent); watch closes it.
    """
    if feed is None:
        feed = TextFeed(vehicle)
    feed.attach(monitor)
    flying: asyncio.Task[object] | None = None
    if fallback is not None:
        flying = asyncio.create_task(fallback.run())
    # The recording stays relative to home (as shared/flights) whatever the destination.
    home = monitor.config.real_home or monitor.config.home
    dest_up = monitor.plan.destination_up_m
    planned = monitor.plan.return_alt_m + dest_up
    events_seen = 0
    settle_heap()
    output.start(ctx)
    stream = vehicle.snapshots(rate_hz)
    try:
        async for snap in stream:
            external = fallback.phase if fallback is not None else None
            if fallback is not None:
                events_seen = _drain_events(fallback, events_seen, monitor, snap.time_s)
            state = monitor.update(snap, external_phase=external)
            if recorder is not None and recorder.stopped is None:
                recorder.write(
                    sample(state, home, planned, dest_up, elsewhere=monitor.config.elsewhere)
                )
                if recorder.stopped is not None:
                    recording_stopped(recorder)
            output.update(state)
            if flying is not None and flying.done():
                monitor.end(_fallback_outcome(flying, fallback.phase if fallback else state.phase))
            if stop is not None and stop.is_set():
                reason = INTERRUPTED_FALLBACK if fallback is not None else INTERRUPTED_NATIVE
                monitor.end(Outcome(stopsignals.code(), stopsignals.said(reason)))
            if monitor.outcome is not None:
                break
    finally:
        aclose = getattr(stream, "aclose", None)
        if aclose is not None:
            with contextlib.suppress(Exception):
                await aclose()
        if flying is not None and not flying.done():
            flying.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await flying
        await feed.aclose()
    final = monitor.outcome
    if fallback is not None and final is not None and stopsignals.is_stop(final.code):
        final = Outcome(final.code, stopsignals.said(_interrupted_reason(fallback, events_seen)))
    summary = monitor.summary(final)
    summary = replace(summary, outcome=record_outcome(summary.outcome, recorder))
    output.finish(summary)
    return summary


def recording_stopped(recorder: Recorder) -> None:
    """Said once, on stderr, the moment --record fails: the watch itself goes on."""
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.write(
            f"rtlctl: recording stopped: --record {recorder.path}: {recorder.stopped} after "
            f"{recorder.rows} row(s); still watching the return\n")
        sys.stderr.flush()


def record_outcome(outcome: Outcome, recorder: Recorder | None) -> Outcome:
    """The outcome once the recording is taken into account: a return that ended well with an
    incomplete record is RECORD_INCOMPLETE (10). Decided here, before the summary is shown, so
    the summary (its JSON `exit_code`, its `result` line) states the code the process exits with.
    """
    if recorder is None or recorder.stopped is None or outcome.code is not ExitCode.OK:
        return outcome
    return Outcome(ExitCode.RECORD_INCOMPLETE, (
        f"{outcome.reason}, but the recording is incomplete: --record "
        f"{recorder.path}: {recorder.stopped} after {recorder.rows} row(s)"))
