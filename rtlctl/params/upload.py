"""All-or-nothing parameter upload: plan → write → read back → verify → roll back.

A half-applied Return configuration is worse than none, so the upload either ends with every
value read back as requested, or with every changed value restored and read back as it was — and
when the link makes both impossible, the report says exactly what is known, never more: a value
counts as written only when the vehicle reported it.

The vehicle is reached through `ParamTransport` (implemented in rtlctl/params/batch.py),
so every decision here is tested against in-memory vehicles without a network.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

from rtlctl.base import stopsignals
from rtlctl.base.errors import ExitCode
from rtlctl.base.paramcodec import ParamType
from rtlctl.core.settings import Target, Value
from rtlctl.params.validate import format_value, values_match


@dataclass(frozen=True)
class WireValue:
    """A value as the vehicle reported it (PARAM_VALUE), decoded."""

    name: str
    type: ParamType
    value: Value
    int_bits: int = 32  # an INT16/INT8 parameter (ArduPilot) says so in PARAM_VALUE


@dataclass(frozen=True)
class WriteResult:
    """What a batch write learnt about each parameter.

    `readback`: the value the vehicle is known to hold after every PARAM_SET sent for it was
    handled — backed by a read's answer when it is the new value (the verification), by an echo
    when the vehicle kept another value (a refusal). `echoes`: for a parameter without that,
    the last value the vehicle reported, if any: another value it is known to hold (nothing
    sent since can change it), or the new value without a read's answer behind it (which
    counts as unknown)."""

    echoes: dict[str, WireValue]
    readback: dict[str, WireValue]


class ParamTransport(Protocol):
    """Batch reads and writes. Both retry what is unanswered until `patience_s` passes with no
    answer at all (any answer restarts the wait), then return what they have."""

    async def read(self, names: Sequence[str], *, patience_s: float) -> dict[str, WireValue]:
        """Current values; a name missing from the result got no answer."""
        ...

    async def write(self, values: Sequence[WireValue], *, patience_s: float) -> WriteResult:
        """Send every value and read each back (PX4 echoes a PARAM_SET with the value it now
        holds — the old one if it ignored the write — and answers a read issued after the set
        with the value after it). A name missing from `readback` was not verified."""
        ...


class Outcome(StrEnum):
    UNCHANGED = "unchanged"  # already had the requested value; nothing sent
    WOULD_WRITE = "would-write"  # --dry-run
    SKIPPED = "skipped"  # the autopilot does not have this parameter
    WRITTEN = "written"  # written and read back equal to the new value
    NOT_WRITTEN = "not-written"  # read back (or known) at its old value
    REFUSED = "refused"  # the vehicle did not take the new value; caused the rollback
    ROLLED_BACK = "rolled-back"  # was written, then restored and read back at the old value
    RESTORE_FAILED = "restore-failed"  # could not be restored to the old value
    UNKNOWN = "unknown"  # no read-back: may or may not hold the new value


class Result(StrEnum):
    APPLIED = "applied"
    NO_CHANGE = "no-change"
    DRY_RUN = "dry-run"
    ROLLED_BACK = "rolled-back"
    ROLLBACK_INCOMPLETE = "rollback-incomplete"
    LINK_LOST = "link-lost"
    INTERRUPTED = "interrupted"  # Ctrl-C during the write: every changed value put back


@dataclass(frozen=True)
class PlanRow:
    name: str
    type: ParamType
    unit: str
    old: Value | None  # None: the vehicle does not have it
    new: Value
    origin: str

    @property
    def action(self) -> str:
        if self.old is None:
            return "skip"
        return "keep" if values_match(self.type, self.old, self.new) else "write"


@dataclass(frozen=True)
class Plan:
    rows: tuple[PlanRow, ...]

    @property
    def writes(self) -> tuple[PlanRow, ...]:
        return tuple(r for r in self.rows if r.action == "write")

    @property
    def skipped(self) -> tuple[PlanRow, ...]:
        return tuple(r for r in self.rows if r.action == "skip")


@dataclass
class RowReport:
    name: str
    type: ParamType
    unit: str
    old: Value | None
    new: Value
    outcome: Outcome
    final: Value | None = None  # the last value the vehicle reported; None = not known
    detail: str = ""

    def as_json(self) -> dict[str, object]:
        return {
            "name": self.name,
            "type": self.type.value,
            "unit": self.unit,
            "old": _json_value(self.type, self.old),
            "new": _json_value(self.type, self.new),
            "final": _json_value(self.type, self.final),
            "outcome": self.outcome.value,
            "detail": self.detail,
        }


def _json_value(ptype: ParamType, v: Value | None) -> int | float | None:
    if v is None:
        return None
    return int(v) if ptype is ParamType.INT32 else float(format_value(ptype, v))


@dataclass
class UploadReport:
    result: Result
    exit_code: ExitCode
    message: str
    rows: list[RowReport]
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.exit_code is ExitCode.OK

    def by_outcome(self, outcome: Outcome) -> list[str]:
        return [r.name for r in self.rows if r.outcome is outcome]


def make_plan(targets: Sequence[Target], current: Mapping[str, WireValue]) -> Plan:
    """Pair each validated target with the vehicle's current value (None if it lacks it)."""
    rows = []
    for t in targets:
        cur = current.get(t.name)
        ptype = cur.type if cur is not None else (t.type or ParamType.FLOAT)
        unit = t.spec.unit if t.spec is not None else ""
        rows.append(PlanRow(t.name, ptype, unit, None if cur is None else cur.value,
                            t.value, t.origin))
    return Plan(tuple(rows))


def _base_rows(plan: Plan) -> dict[str, RowReport]:
    out: dict[str, RowReport] = {}
    for r in plan.rows:
        if r.action == "skip":
            out[r.name] = RowReport(r.name, r.type, r.unit, None, r.new, Outcome.SKIPPED,
                                    detail="this autopilot does not have it")
        elif r.action == "keep":
            out[r.name] = RowReport(r.name, r.type, r.unit, r.old, r.new, Outcome.UNCHANGED,
                                    final=r.old, detail="already set")
    return out


def dry_run_report(plan: Plan, warnings: Sequence[str] = ()) -> UploadReport:
    rows = _base_rows(plan)
    for r in plan.writes:
        rows[r.name] = RowReport(r.name, r.type, r.unit, r.old, r.new, Outcome.WOULD_WRITE,
                                 final=r.old)
    n = len(plan.writes)
    return UploadReport(Result.DRY_RUN, ExitCode.OK,
                        f"dry run: {n} parameter(s) would change; nothing was written",
                        [rows[r.name] for r in plan.rows], list(warnings))


async def execute(
    plan: Plan, transport: ParamTransport, *, patience_s: float, warnings: Sequence[str] = ()
) -> UploadReport:
    """Write the plan's changes all-or-nothing and report every parameter honestly."""
    started = time.monotonic()
    rows = _base_rows(plan)
    writes = plan.writes
    order = [r.name for r in plan.rows]

    def finish(result: Result, code: ExitCode, message: str) -> UploadReport:
        return UploadReport(result, code, message, [rows[n] for n in order], list(warnings),
                            time.monotonic() - started)

    if not writes:
        return finish(Result.NO_CHANGE, ExitCode.OK,
                      "every parameter already has the requested value; nothing was written")

    new_values = [WireValue(r.name, r.type, r.new) for r in writes]
    written = await transport.write(new_values, patience_s=patience_s)
    state = classify_after_write(writes, written.echoes, written.readback)
    for r in writes:
        s = state[r.name]
        rows[r.name] = RowReport(r.name, r.type, r.unit, r.old, r.new, s.outcome,
                                 final=s.final, detail=s.detail)

    if all(state[r.name].outcome is Outcome.WRITTEN for r in writes):
        return finish(Result.APPLIED, ExitCode.OK,
                      f"{len(writes)} parameter(s) written and read back")

    if any(state[r.name].outcome is Outcome.UNKNOWN for r in writes):
        return finish(Result.LINK_LOST, ExitCode.LINK_LOST, link_lost_message(rows, order))

    # Every changed parameter answered, and at least one does not hold its new value: undo the
    # ones that changed, then read them back.
    refused = [r.name for r in writes if state[r.name].outcome is Outcome.REFUSED]
    to_restore = [r for r in writes if needs_restore(r, state[r.name].final)]
    restored: dict[str, WireValue] = {}
    if to_restore:
        undo = await transport.write([WireValue(r.name, r.type, r.old) for r in to_restore
                                      if r.old is not None], patience_s=patience_s)
        restored = dict(undo.readback)
        missing = [r.name for r in to_restore if r.name not in restored]
        if missing:  # one more plain read before calling a restore unconfirmed
            restored.update(await transport.read(missing, patience_s=patience_s))
    incomplete: list[str] = []
    unknown = False
    for r in to_restore:
        assert r.old is not None
        got = restored.get(r.name)
        if got is not None and values_match(r.type, got.value, r.old):
            rows[r.name].outcome = Outcome.ROLLED_BACK
            rows[r.name].final = got.value
            rows[r.name].detail = "restored to the old value and read back"
        else:
            incomplete.append(r.name)
            rows[r.name].outcome = Outcome.RESTORE_FAILED
            rows[r.name].final = None if got is None else got.value
            if got is None:
                unknown = True
                rows[r.name].detail = "restore not confirmed: no answer from the vehicle"
            else:
                rows[r.name].detail = (
                    f"restore refused: the vehicle holds {format_value(r.type, got.value)}"
                )
    cause = ", ".join(refused) if refused else "a read-back mismatch"
    if not incomplete:
        return finish(
            Result.ROLLED_BACK, ExitCode.REFUSED,
            f"the vehicle did not take {cause}; every changed parameter was restored and read "
            "back at its old value — fix the cause and run set-params again",
        )
    code = ExitCode.LINK_LOST if unknown else ExitCode.REFUSED
    return finish(
        Result.ROLLBACK_INCOMPLETE, code,
        f"the vehicle did not take {cause}, and restoring {', '.join(incomplete)} "
        "was not confirmed; check them with `rtlctl get-params` before flight",
    )


async def execute_or_roll_back(
    plan: Plan, transport: ParamTransport, *, patience_s: float, interrupted: asyncio.Event,
    warnings: Sequence[str] = (),
) -> UploadReport:
    """`execute`, unless Ctrl-C (`interrupted`) comes before it is over: then nothing more of
    the new values is sent, and every parameter it was changing is written back to its old
    value and read back — an interrupted upload is never left half-applied."""
    work = asyncio.ensure_future(
        execute(plan, transport, patience_s=patience_s, warnings=warnings))
    stop = asyncio.ensure_future(interrupted.wait())
    try:
        await asyncio.wait({work, stop}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        stop.cancel()
    if work.done():
        return work.result()
    work.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await work
    return await roll_back_interrupted(plan, transport, patience_s=patience_s,
                                       warnings=warnings)


async def roll_back_interrupted(
    plan: Plan, transport: ParamTransport, *, patience_s: float, warnings: Sequence[str] = (),
) -> UploadReport:
    """Put every parameter of the plan's writes back to its old value and say how many the
    vehicle confirmed: "rolled back N of N"."""
    started = time.monotonic()
    rows = _base_rows(plan)
    restore = [r for r in plan.writes if r.old is not None]
    undo = await transport.write([WireValue(r.name, r.type, r.old) for r in restore
                                  if r.old is not None], patience_s=patience_s)
    got = dict(undo.readback)
    missing = [r.name for r in restore if r.name not in got]
    if missing:
        got.update(await transport.read(missing, patience_s=patience_s))
    failed: list[str] = []
    for r in restore:
        assert r.old is not None
        back = got.get(r.name)
        ok = back is not None and values_match(r.type, back.value, r.old)
        rows[r.name] = RowReport(
            r.name, r.type, r.unit, r.old, r.new,
            Outcome.ROLLED_BACK if ok else Outcome.RESTORE_FAILED,
            final=None if back is None else back.value,
            detail="interrupted: restored to the old value and read back" if ok
            else "interrupted: restore not confirmed")
        if not ok:
            failed.append(r.name)
    n = len(restore)
    message = (f"interrupted ({stopsignals.name()}) during the write: rolled back "
               f"{n - len(failed)} of {n} parameter(s) to their old values and read them back")
    if failed:
        message += (f"; not confirmed: {', '.join(failed)} — check them with "
                    "`rtlctl get-params` before flight")
    else:
        message += "; the vehicle is as it was"
    return UploadReport(Result.INTERRUPTED, stopsignals.code(), message,
                        [rows[r.name] for r in plan.rows], list(warnings),
                        time.monotonic() - started)


@dataclass(frozen=True)
class RowState:
    outcome: Outcome
    final: Value | None
    detail: str = ""


def classify_after_write(
    writes: Sequence[PlanRow],
    echoes: Mapping[str, WireValue],
    readback: Mapping[str, WireValue],
) -> dict[str, RowState]:
    """What each written parameter now is, from the read-back (the echo only as a fallback
    for knowing the value the vehicle kept; it never makes a write count as verified)."""
    out: dict[str, RowState] = {}
    for r in writes:
        assert r.old is not None
        got = readback.get(r.name)
        if got is None:
            echo = echoes.get(r.name)
            if echo is not None and not values_match(r.type, echo.value, r.new):
                # The vehicle said it kept another value and nothing else was sent for it since.
                out[r.name] = RowState(
                    Outcome.REFUSED if not values_match(r.type, echo.value, r.old)
                    else Outcome.NOT_WRITTEN,
                    echo.value, "the vehicle answered the write with "
                    f"{format_value(r.type, echo.value)}; no read-back")
            elif echo is not None:
                out[r.name] = RowState(Outcome.UNKNOWN, None,
                                       "the vehicle echoed the new value, but no read-back "
                                       "confirmed it: value not known")
            else:
                out[r.name] = RowState(Outcome.UNKNOWN, None,
                                       "no read-back from the vehicle: value not known")
            continue
        if got.type is not r.type:
            out[r.name] = RowState(Outcome.REFUSED, got.value,
                                   f"the vehicle reports it as {got.type.value}")
        elif values_match(r.type, got.value, r.new):
            out[r.name] = RowState(Outcome.WRITTEN, got.value, "read back")
        else:
            out[r.name] = RowState(Outcome.REFUSED, got.value,
                                   f"read back {format_value(r.type, got.value)}, "
                                   f"not {format_value(r.type, r.new)}")
    # A link loss is decided on the whole batch: refused rows stay refused.
    return out


def needs_restore(row: PlanRow, final: Value | None) -> bool:
    """Restore whatever might not be at its old value."""
    assert row.old is not None
    return final is None or not values_match(row.type, final, row.old)


def link_lost_message(rows: Mapping[str, RowReport], order: Sequence[str]) -> str:
    written = [n for n in order if rows[n].outcome is Outcome.WRITTEN]
    unchanged = [
        n for n in order
        if rows[n].outcome in (Outcome.NOT_WRITTEN, Outcome.UNCHANGED)
        or (rows[n].outcome is Outcome.REFUSED and rows[n].final is not None
            and rows[n].old is not None
            and values_match(rows[n].type, rows[n].final, rows[n].old))  # type: ignore[arg-type]
    ]
    unknown = [n for n in order if rows[n].outcome is Outcome.UNKNOWN]
    other = [n for n in order if n not in written and n not in unchanged and n not in unknown
             and rows[n].outcome is Outcome.REFUSED]

    def names(xs: list[str]) -> str:
        return ", ".join(xs) if xs else "none"

    extra = f"; at another value: {names(other)}" if other else ""
    return (
        f"link lost mid-upload: known written: {names(written)}; known unchanged: "
        f"{names(unchanged)}; unknown: {names(unknown)}{extra} — reconnect and run "
        "set-params again (get-params shows the values)"
    )
