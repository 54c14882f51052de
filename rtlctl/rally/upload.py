"""The all-or-nothing rally upload: write, read back, compare; on any difference put the
previous set back and verify that too.

Only a read-back counts: PX4 acks a list it stored, but the point of the check is the list as
stored (a corrupted item, a frame changed on the way). PX4 itself never half-applies a list (it
writes into its inactive storage and switches on the final item), so a refused or interrupted
upload leaves the previous points in place — which the code below checks rather than assumes.

The transfers go through `RallyIO`, so this logic is tested against the sim end to end and
against a scripted fake for the rare branches (a restore that fails too).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

from rtlctl.base.errors import ExitCode, LinkLostError, RefusedError
from rtlctl.base.waypoints import RallyPoint
from rtlctl.core.px4_release import ReleaseQuirks
from rtlctl.rally.validate import mismatch

BUSY_RETRIES = 4  # uploads started again after an answer in BUSY_RESULTS
# Answers that mean "a transfer got in the way", not "no": PX4 acks a repeated MISSION_COUNT
# during an upload with ERROR and stays in that upload until its 5 s timeout (MAVSDK reports
# PROTOCOL_ERROR or ERROR); seen at 20 % loss. Refusals proper (DENIED, NO_SPACE) are final.
BUSY_RESULTS = frozenset({"ERROR", "BUSY", "PROTOCOL_ERROR", "INVALID_SEQUENCE"})


class RallyIO(Protocol):
    async def download(self) -> tuple[RallyPoint, ...]: ...

    async def upload(self, points: Sequence[RallyPoint]) -> None:
        """Replace the vehicle's rally points (an empty sequence clears them)."""


class Result(StrEnum):
    APPLIED = "applied"
    NO_CHANGE = "no-change"
    DRY_RUN = "dry-run"
    CLEARED = "cleared"
    ROLLED_BACK = "rolled-back"
    ROLLBACK_INCOMPLETE = "rollback-incomplete"
    REFUSED = "refused"
    LINK_LOST = "link-lost"
    INVALID = "invalid"
    NO_VEHICLE = "no-vehicle"


_EXIT = {
    Result.APPLIED: ExitCode.OK, Result.NO_CHANGE: ExitCode.OK, Result.DRY_RUN: ExitCode.OK,
    Result.CLEARED: ExitCode.OK, Result.ROLLED_BACK: ExitCode.REFUSED,
    Result.ROLLBACK_INCOMPLETE: ExitCode.REFUSED, Result.REFUSED: ExitCode.REFUSED,
    Result.LINK_LOST: ExitCode.LINK_LOST, Result.INVALID: ExitCode.USAGE,
    Result.NO_VEHICLE: ExitCode.NO_VEHICLE,
}


def result_for_exit(code: ExitCode) -> Result:
    return {ExitCode.USAGE: Result.INVALID, ExitCode.NO_VEHICLE: Result.NO_VEHICLE,
            ExitCode.LINK_LOST: Result.LINK_LOST}.get(code, Result.REFUSED)


@dataclass
class RallyReport:
    result: Result
    message: str
    requested: tuple[RallyPoint, ...]
    previous: tuple[RallyPoint, ...] | None
    final: tuple[RallyPoint, ...] | None  # the last list the vehicle reported; None: unknown
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def exit_code(self) -> ExitCode:
        return _EXIT[self.result]

    @property
    def ok(self) -> bool:
        return self.exit_code == ExitCode.OK


async def upload_retrying_busy(io: RallyIO, points: Sequence[RallyPoint],
                               retries: int = BUSY_RETRIES) -> None:
    """Upload; a BUSY_RESULTS answer (a transfer got in the way) is retried up to `retries`
    times, a second apart (each attempt is bounded by the link's own timeout). DENIED,
    NO_SPACE and the rest are final."""
    for attempt in range(retries + 1):
        try:
            await io.upload(points)
            return
        except RefusedError as exc:
            if getattr(exc, "result", None) not in BUSY_RESULTS or attempt == retries:
                raise
        await asyncio.sleep(1.0)


def _n(points: Sequence[RallyPoint] | None) -> str:
    return "an unknown number of" if points is None else str(len(points))


async def execute(
    io: RallyIO, requested: tuple[RallyPoint, ...], previous: tuple[RallyPoint, ...],
    warnings: list[str] | None = None, quirks: ReleaseQuirks | None = None,
) -> RallyReport:
    """Upload `requested`, verify, and restore `previous` on any difference (`quirks`: the
    PX4 release's, whose read-back may report frame 6 for 3 and 5 for 0)."""
    t0 = time.monotonic()
    warns = list(warnings or [])

    def report(result: Result, message: str, final: tuple[RallyPoint, ...] | None) -> RallyReport:
        return RallyReport(result, message, requested, previous, final, warns,
                           time.monotonic() - t0)

    try:
        await upload_retrying_busy(io, requested)
    except LinkLostError as exc:
        return report(Result.LINK_LOST, (
            f"link lost while writing {len(requested)} rally point(s) ({exc.message}); the "
            f"vehicle has either its previous {len(previous)} point(s) (PX4 keeps them unless "
            "the upload completed) or the new ones: run `rtlctl rally get` once the link is "
            "back"), None)
    except RefusedError as exc:
        try:
            now = await io.download()
        except (LinkLostError, RefusedError):
            return report(Result.LINK_LOST, (
                f"the vehicle refused the rally points ({exc.message}), then the link was lost "
                f"before rtlctl could check them; PX4 keeps its previous {len(previous)} "
                "point(s) after a refusal: run `rtlctl rally get` once the link is back"), None)
        if mismatch(previous, now, quirks) is None:
            return report(Result.REFUSED, (
                f"the vehicle refused the upload ({exc.message}); it still has its previous "
                f"{len(previous)} rally point(s) (verified)"), now)
        why = f"the vehicle refused the upload ({exc.message}) and its list changed"
        return await _restore(io, previous, why, report, quirks)

    for attempt in range(2):
        try:
            stored = await io.download()
        except (LinkLostError, RefusedError) as exc:
            return report(Result.LINK_LOST, (
                f"the vehicle acknowledged {len(requested)} rally point(s) but reading them "
                f"back failed ({exc.message}); they are most likely stored, unverified: run "
                "`rtlctl rally get` once the link is back"), None)
        if attempt or mismatch(requested, stored, quirks) is None or mismatch(
                previous, stored, quirks):
            break
        # Exactly the previous list: this upload never took effect on the vehicle (an ack PX4
        # repeated for an earlier upload was taken for it). Nothing changed, so once more.
        try:
            await upload_retrying_busy(io, requested)
        except (LinkLostError, RefusedError):
            break
    differs = mismatch(requested, stored, quirks)
    if differs is None:
        return report(Result.APPLIED, f"wrote and verified {len(requested)} rally point(s)",
                      stored)
    return await _restore(io, previous, f"the read-back differs: {differs}", report, quirks)


async def _restore(io: RallyIO, previous: tuple[RallyPoint, ...], why: str,
                   report: _ReportFn, quirks: ReleaseQuirks | None = None) -> RallyReport:
    try:
        await upload_retrying_busy(io, previous)
        back = await io.download()
    except (LinkLostError, RefusedError) as exc:
        return report(Result.ROLLBACK_INCOMPLETE, (
            f"{why}; restoring the previous {len(previous)} rally point(s) failed too "
            f"({exc.message}): check the vehicle with `rtlctl rally get` and rerun"), None)
    again = mismatch(previous, back, quirks)
    if again is None:
        return report(Result.ROLLED_BACK, (
            f"{why}; restored the previous {len(previous)} rally point(s) (verified): nothing "
            "changed"), back)
    return report(Result.ROLLBACK_INCOMPLETE, (
        f"{why}; the restore of the previous {len(previous)} rally point(s) reads back wrong "
        f"too ({again}): check the vehicle with `rtlctl rally get`"), back)


class _ReportFn(Protocol):
    def __call__(self, result: Result, message: str,
                 final: tuple[RallyPoint, ...] | None) -> RallyReport: ...
