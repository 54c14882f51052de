"""`return --watch --all` and `watch --all`: the one-vehicle workflow on every vehicle, under one
supervisor that owns the screen and the exit code.

The per-vehicle code (rtlctl.flows.returning, .following) runs unchanged, one task per vehicle
on the fleet's one loop; it does not know it is in a fleet. What the supervisor adds:

- before anything is sent, every vehicle's pre-checks: when one cannot return (on the ground,
  disarmed, no fix or home) the whole command is refused, naming each (exit 4, nothing sent to
  any vehicle) — a crew that says "everyone come home" must not find out later that one did
  not; `--skip-unready` returns the others and names the skipped ones;
- one confirmation for all; one Ctrl-C for all (rtlctl.base.interrupts.interrupt_event is shared);
- the screen: on a terminal one fleet table (rtlctl.ui.dashboard.fleet) redrawn at 2 Hz by one
  screen, whatever the number of vehicles; otherwise each vehicle's own lines, every one carrying
  its `sysid` (a JSON field, or a `sysid N:` prefix), then a fleet summary;
- the exit code: 0 when every vehicle landed or holds as configured, else the most serious
  per-vehicle code (rtlctl.base.fleetrun.SEVERITY: 143, 129, 130, 7, 6, 5, 8, 4, 9, 3, 2, 74,
  10, 1).

Per-vehicle output is told apart by a context variable set in each vehicle's task: its lines
on stdout and stderr are tagged with its system id as they are written.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import io
import json
import sys
import time
from collections import deque
from collections.abc import AsyncGenerator, Awaitable, Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, TextIO

from rich.console import Console

from rtlctl.base.errors import ExitCode, RefusedError, RtlctlError
from rtlctl.base.fleetrun import most_serious
from rtlctl.base.outpaths import per_vehicle_path
from rtlctl.base.selection import id_list
from rtlctl.core.monitor import MonitorState, Summary
from rtlctl.flows.following import run_watch
from rtlctl.flows.return_request import ReturnRequest
from rtlctl.flows.returning import run_return
from rtlctl.flows.trigger import TELEMETRY_WAIT_S, Confirm, ask, return_refusal
from rtlctl.flows.watch import LineOutput, Output
from rtlctl.ui import dashboard
from rtlctl.ui.dashboard.fleet import FleetRow, FleetTable
from rtlctl.ui.screen import InPlace

if TYPE_CHECKING:
    from rtlctl.vehicle import Vehicle
    from rtlctl.vehicle.fleet import Straggler

TABLE_INTERVAL_S = 0.5  # the fleet table is redrawn at 2 Hz ...
TABLE_EVENT_INTERVAL_S = 0.2  # ... and sooner on a phase change or an ending, at most 5 Hz
MESSAGES_SHOWN = 3

CURRENT_SYSID: contextvars.ContextVar[int | None] = contextvars.ContextVar(
    "rtlctl_fleet_sysid", default=None
)


# --------------------------------------------------------------------------- tagged streams


def tag_line(line: str, sysid: int) -> str:
    """A vehicle's output line with its system id: a JSON object gains a "sysid" key first, any
    other line a `sysid N: ` prefix."""
    if line.startswith("{"):
        try:
            record = json.loads(line)
        except ValueError:
            record = None
        if isinstance(record, dict):
            return json.dumps({"sysid": sysid, **record}, ensure_ascii=False, allow_nan=False)
    return f"sysid {sysid}: {line}"


class TaggedStream(io.TextIOBase):
    """Stands in for stdout/stderr while a fleet runs: lines written from a vehicle's task carry
    its system id; lines from the supervisor pass unchanged. `sink`, when set, takes the tagged
    lines instead of the real stream (the live table shows them)."""

    def __init__(self, real: TextIO, sink: Callable[[str], None] | None = None) -> None:
        self.real = real
        self.sink = sink
        self._partial: dict[int | None, str] = {}

    def write(self, text: str) -> int:
        sysid = CURRENT_SYSID.get()
        buffered = self._partial.pop(sysid, "") + text
        *lines, rest = buffered.split("\n")
        if rest:
            self._partial[sysid] = rest
        for line in lines:
            out = line if sysid is None else tag_line(line, sysid)
            if self.sink is not None and sysid is not None:
                self.sink(out)
            else:
                self.real.write(out + "\n")
        return len(text)

    def flush(self) -> None:
        self.real.flush()

    def isatty(self) -> bool:
        return self.real.isatty()


@contextlib.contextmanager
def tagged_output(stderr_sink: Callable[[str], None] | None = None) -> Iterator[None]:
    out, err = sys.stdout, sys.stderr
    sys.stdout = TaggedStream(out)
    sys.stderr = TaggedStream(err, stderr_sink)
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        sys.stdout, sys.stderr = out, err


# --------------------------------------------------------------------------- the live table


class FleetBoard:
    """One table for every vehicle, drawn in place at a low rate by one screen."""

    def __init__(
        self,
        console: Console,
        title: str,
        sysids: Sequence[int],
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.console = console
        self.clock = clock
        self.rows: dict[int, FleetRow] = {s: FleetRow(s) for s in sysids}
        self.messages: deque[str] = deque(maxlen=MESSAGES_SHOWN)
        self.frames = 0
        self._table = FleetTable(title)
        # The terminal as it is now: while the fleet runs, sys.stdout tags vehicles' lines.
        self._file = console.file
        self._screen: InPlace | None = None
        self._drawn_s: float | None = None
        self._dirty = False

    def start(self) -> None:
        self._screen = InPlace(self.console, self._file)
        self.draw(force=True)

    def note(self, sysid: int, note: str) -> None:
        self.rows[sysid] = replace(self.rows[sysid], note=note)
        self.draw(event=True)

    def add(self, sysid: int) -> None:
        """A vehicle first heard after the board was drawn (Fleet.stragglers)."""
        self.rows.setdefault(sysid, FleetRow(sysid, note="heard late"))
        self.draw(event=True)

    def message(self, text: str) -> None:
        self.messages.append(text)
        self.draw(event=True)

    def update(self, sysid: int, state: MonitorState) -> None:
        self.rows[sysid] = replace(self.rows[sysid], state=state)
        self.draw(event=state.phase_changed)

    def finish(self, sysid: int, summary: Summary) -> None:
        self.rows[sysid] = replace(self.rows[sysid], summary=summary)
        self.draw(event=True)

    def draw(self, *, event: bool = False, force: bool = False) -> None:
        if self._screen is None:
            return
        now = self.clock()
        since = None if self._drawn_s is None else now - self._drawn_s
        wait = TABLE_EVENT_INTERVAL_S if event else TABLE_INTERVAL_S
        if not force and since is not None and since < wait:
            self._dirty = True
            return
        footer = " · ".join(self.messages) if self.messages else _counts(self.rows.values())
        lines = self._table.lines(list(self.rows.values()), footer)
        self._drawn_s = now
        self._dirty = False
        if self._table.changed or force:
            self._screen.draw(lines)
            self.frames += 1

    def tick(self) -> None:
        """Draw what changed since the last frame once it is due (called by a slow timer)."""
        if self._dirty:
            self.draw()

    def close(self) -> None:
        if self._screen is not None:
            self.draw(force=True)
            self._screen.close()
            self._screen = None


def _counts(rows: Iterable[FleetRow]) -> str:
    rows = list(rows)
    ended = sum(1 for r in rows if r.summary is not None)
    ok = sum(1 for r in rows if r.summary is not None and r.summary.outcome.code is ExitCode.OK)
    return f"{len(rows)} vehicles: {ok} done, {ended - ok} ended otherwise, {len(rows) - ended} "\
        "under way · Ctrl-C stops watching (never the vehicles)"


class BoardOutput:
    """One vehicle's watch Output, feeding the fleet table instead of a screen of its own."""

    def __init__(self, board: FleetBoard, sysid: int) -> None:
        self.board = board
        self.sysid = sysid

    def start(self, ctx: dashboard.Context) -> None:
        pass

    def update(self, state: MonitorState) -> None:
        self.board.update(self.sysid, state)

    def finish(self, summary: Summary) -> None:
        self.board.finish(self.sysid, summary)


class SummaryKeeper:
    """Wraps a vehicle's line Output to keep its summary for the fleet's."""

    def __init__(self, inner: Output) -> None:
        self.inner = inner
        self.summary: Summary | None = None

    def start(self, ctx: dashboard.Context) -> None:
        self.inner.start(ctx)

    def update(self, state: MonitorState) -> None:
        self.inner.update(state)

    def finish(self, summary: Summary) -> None:
        self.summary = summary
        self.inner.finish(summary)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class VehicleResult:
    sysid: int
    code: ExitCode
    result: str
    skipped: bool = False
    late: bool = False  # first heard after Return was sent to the others (Fleet.stragglers)

    def record(self) -> dict[str, Any]:
        return {"sysid": self.sysid, "exit_code": int(self.code), "result": self.result,
                "skipped": self.skipped, "late": self.late}


def fleet_code(results: Sequence[VehicleResult]) -> ExitCode:
    """0 when every vehicle that was asked landed or holds as configured; else the most serious
    per-vehicle code. Vehicles skipped with --skip-unready do not count (they were named)."""
    return most_serious(r.code for r in results if not r.skipped)


def summary_lines(results: Sequence[VehicleResult], code: ExitCode) -> list[str]:
    lines = [f"sysid {r.sysid}: exit {int(r.code)} — {r.result}" for r in results]
    done = sum(1 for r in results if r.code is ExitCode.OK and not r.skipped)
    asked = sum(1 for r in results if not r.skipped)
    skipped = [r.sysid for r in results if r.skipped]
    tail = f"fleet: {done} of {asked} vehicles ended as configured (exit {int(code)})"
    if skipped:
        tail += f"; skipped (not ready): sysid {id_list(skipped)}"
    return [*lines, tail]


# --------------------------------------------------------------------------- the supervisor


async def unready(vehicles: Sequence[Vehicle], timeout_s: float) -> dict[int, str]:
    """Each vehicle that cannot return now, with why (rtlctl.flows.trigger's pre-checks)."""

    async def why(vehicle: Vehicle) -> str | None:
        await vehicle.wait_for_telemetry(min(timeout_s, TELEMETRY_WAIT_S), to_refuse=True)
        return return_refusal(vehicle.snapshot())

    reasons = await asyncio.gather(*(why(v) for v in vehicles))
    return {v.sysid: r for v, r in zip(vehicles, reasons, strict=True) if r is not None}


def refusal_message(reasons: dict[int, str], total: int) -> str:
    parts = "; ".join(f"sysid {s}: {why}" for s, why in sorted(reasons.items()))
    return (
        f"Return not sent to any of the {total} vehicles: {len(reasons)} cannot return — {parts}. "
        "Fix them, or pass --skip-unready to return the others"
    )


async def run_fleet(
    req: ReturnRequest,
    vehicles: Sequence[Vehicle],
    *,
    attach: bool = False,
    skip_unready: bool = False,
    console: Console | None = None,
    confirm: Confirm = ask,
    before_trigger: Callable[[Sequence[Vehicle]], Awaitable[None]] | None = None,
    stragglers: AsyncGenerator[Straggler, None] | None = None,
) -> tuple[ExitCode, list[VehicleResult]]:
    """`return` (or, with `attach`, `watch`) on every vehicle; the fleet's exit code and each
    vehicle's result. Raises RefusedError (exit 4, nothing sent) when a vehicle is not ready.
    `stragglers` (`return --all --yes`): vehicles first heard after the others were chosen,
    each checked and sent Return on its own once heard (`_late_vehicle`)."""
    chosen = list(vehicles)
    skipped: dict[int, str] = {}
    if not attach:
        chosen, skipped = await _ready_and_confirmed(req, chosen, skip_unready, confirm)
        if before_trigger is not None:
            await before_trigger(chosen)
    per_vehicle = replace(req, yes=True)
    board = _board(req, console or Console(), attach, vehicles, skipped)
    keepers: dict[int, SummaryKeeper] = {}

    async def one(vehicle: Vehicle) -> VehicleResult:
        return await _one_vehicle(per_vehicle, vehicle, attach, board, keepers)

    late = None
    if stragglers is not None:
        def late(board: FleetBoard | None) -> Awaitable[list[VehicleResult]]:
            return _late_vehicles(stragglers, per_vehicle, skip_unready, one, board)
    results = await _on_every_vehicle(board, one, chosen, late)
    results += [VehicleResult(s, ExitCode.REFUSED, f"skipped: {why}", skipped=True)
                for s, why in skipped.items()]
    results.sort(key=lambda r: r.sysid)
    return fleet_code(results), results


async def _ready_and_confirmed(
    req: ReturnRequest, chosen: list[Vehicle], skip_unready: bool, confirm: Confirm
) -> tuple[list[Vehicle], dict[int, str]]:
    """The vehicles to trigger and the skipped ones with why. Every check happens before any
    vehicle is sent anything, so a refusal (exit 4) leaves the whole fleet as it was."""
    reasons = await unready(chosen, req.timeout_s)
    if reasons and not skip_unready:
        raise RefusedError(refusal_message(reasons, len(chosen)))
    ready = [v for v in chosen if v.sysid not in reasons]
    if not ready:
        raise RefusedError(refusal_message(reasons, len(chosen)))
    if not req.yes:
        ids = id_list(v.sysid for v in ready)
        question = f"Send Return to {len(ready)} vehicles (sysid {ids}) now?"
        if not await confirm(question):
            raise RefusedError("Return not confirmed: nothing was sent to any vehicle")
    return ready, reasons


def _board(
    req: ReturnRequest,
    console: Console,
    attach: bool,
    vehicles: Sequence[Vehicle],
    skipped: dict[int, str],
) -> FleetBoard | None:
    """The live fleet board, only when a person watches a terminal (never under --json)."""
    if not (req.watch and not req.as_json and console.is_terminal):
        return None
    what = "watch" if attach else "return"
    board = FleetBoard(console, f"rtlctl {what} --all · {len(vehicles)} vehicles",
                       [v.sysid for v in vehicles])
    for sysid, why in skipped.items():
        board.note(sysid, f"skipped: {why}")
    return board


async def _one_vehicle(
    req: ReturnRequest,
    vehicle: Vehicle,
    attach: bool,
    board: FleetBoard | None,
    keepers: dict[int, SummaryKeeper],
) -> VehicleResult:
    """One vehicle's return (or watch); its error becomes its result, never the fleet's, so
    one vehicle failing does not stop the others."""
    CURRENT_SYSID.set(vehicle.sysid)
    if req.record is not None:
        req = replace(req, record=per_vehicle_path(req.record, vehicle.sysid))
    output: Output
    if board is not None:
        output = BoardOutput(board, vehicle.sysid)
    else:
        output = keepers.setdefault(
            vehicle.sysid, SummaryKeeper(LineOutput(as_json=req.as_json))
        )
    try:
        if attach:
            code = await run_watch(req, vehicle, output=output)
        else:
            code = await run_return(req, vehicle, output=output)
    except RtlctlError as exc:
        if board is not None:
            board.note(vehicle.sysid, f"exit {int(exc.exit_code)}: {exc.message}")
        else:
            sys.stderr.write(f"rtlctl: {exc.message}\n")
        return VehicleResult(vehicle.sysid, exc.exit_code, exc.message)
    summary = board.rows[vehicle.sysid].summary if board else keepers[vehicle.sysid].summary
    if summary is not None:
        result = summary.outcome.reason
    else:
        result = "Return engaged (not watching)" if code == 0 else f"exit {code}"
    return VehicleResult(vehicle.sysid, ExitCode(code), result)


LATE = "first heard after Return was sent to the others"


async def _late_vehicles(
    stragglers: AsyncGenerator[Straggler, None],
    req: ReturnRequest,
    skip_unready: bool,
    one: Callable[[Vehicle], Awaitable[VehicleResult]],
    board: FleetBoard | None,
) -> list[VehicleResult]:
    """The vehicles of `--all` first heard after the others were sent Return (a vehicle that
    sends only its 1 Hz HEARTBEAT can be): each gets the same checks on its own and Return
    when it passes, or is named with why not. The all-or-nothing refusal covers the vehicles
    heard before the trigger; one heard later can only be added, never hold the others back."""
    async def late_one(late: Straggler) -> VehicleResult:
        if late.vehicle is None:
            assert late.problem is not None
            return VehicleResult(late.sysid, late.problem.exit_code,
                                 f"{LATE}; not sent: {late.problem.message}", late=True)
        reasons = await unready([late.vehicle], req.timeout_s)
        if late.sysid in reasons:
            return VehicleResult(late.sysid, ExitCode.REFUSED,
                                 f"{LATE}; not sent: {reasons[late.sysid]}",
                                 skipped=skip_unready, late=True)
        return replace(await one(late.vehicle), late=True)

    async with asyncio.TaskGroup() as group, contextlib.aclosing(stragglers):
        tasks = []
        async for late in stragglers:
            if board is not None:
                board.add(late.sysid)
            else:
                sys.stderr.write(f"rtlctl: sysid {late.sysid} {LATE}: checking it\n")
            tasks.append(group.create_task(late_one(late)))
    return [task.result() for task in tasks]


async def _on_every_vehicle(
    board: FleetBoard | None,
    one: Callable[[Vehicle], Awaitable[VehicleResult]],
    chosen: list[Vehicle],
    late: Callable[[FleetBoard | None], Awaitable[list[VehicleResult]]] | None = None,
) -> list[VehicleResult]:
    """Every vehicle at once on the one event loop (and those heard late, as they come); the
    board (if any) is closed whatever happens, so the terminal is left usable after Ctrl-C."""
    sink = board.message if board is not None else None
    with tagged_output(sink):
        ticker: asyncio.Task[None] | None = None
        if board is not None:
            board.start()
            ticker = asyncio.create_task(_tick(board))
        try:
            if late is None:
                return list(await asyncio.gather(*(one(v) for v in chosen)))
            first, later = await asyncio.gather(
                asyncio.gather(*(one(v) for v in chosen)), late(board))
            return [*first, *later]
        finally:
            if ticker is not None:
                ticker.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await ticker
            if board is not None:
                board.close()


async def _tick(board: FleetBoard) -> None:
    while True:
        await asyncio.sleep(TABLE_INTERVAL_S)
        board.tick()


def report(results: Sequence[VehicleResult], code: ExitCode, *, as_json: bool) -> None:
    """The fleet summary: JSON `{"event": "fleet_summary", ...}` or one line per vehicle."""
    if as_json:
        record = {"event": "fleet_summary", "exit_code": int(code),
                  "vehicles": [r.record() for r in results]}
        sys.stdout.write(json.dumps(record, allow_nan=False) + "\n")
        sys.stdout.flush()
        return
    for line in summary_lines(results, code):
        sys.stdout.write(line + "\n")
    sys.stdout.flush()
    if code is not ExitCode.OK:
        worst = [r for r in results if r.code is code and not r.skipped]
        who = f"sysid {id_list(r.sysid for r in worst)}"
        sys.stderr.write(f"rtlctl: fleet exit {int(code)} ({who}): {worst[0].result}\n")
        sys.stderr.flush()
