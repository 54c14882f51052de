"""Issue 20 §4, the rule under the end-to-end test: a Ctrl-C after any number of the writes
leaves every value as it was and says "rolled back N of N" (in-memory vehicle, every interleaving).
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass, field

from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.errors import ExitCode
from rtlctl.base.paramcodec import ParamType
from rtlctl.params.session import Context
from rtlctl.params.upload import (
    Result,
    UploadReport,
    WireValue,
    WriteResult,
    execute_or_roll_back,
    make_plan,
)
from tests.test_params_upload import BOOT, PROFILE, _targets


@dataclass
class SteppingVehicle:
    """Applies one PARAM_SET per loop step, and sets `interrupted` after `stop_after` sets."""

    values: dict[str, tuple[ParamType, float]]
    stop_after: int
    interrupted: asyncio.Event
    sets: int = 0
    log: list[str] = field(default_factory=list)

    async def read(self, names: Sequence[str], *, patience_s: float) -> dict[str, WireValue]:
        return {n: WireValue(n, *self.values[n]) for n in names if n in self.values}

    async def write(self, values: Sequence[WireValue], *, patience_s: float) -> WriteResult:
        for w in values:
            await asyncio.sleep(0)
            t, _ = self.values[w.name]
            self.values[w.name] = (t, float(w.value))
            self.sets += 1
            self.log.append(w.name)
            if self.sets == self.stop_after:
                self.interrupted.set()
                await asyncio.sleep(0.01)  # the Ctrl-C lands while this write is in flight
        return WriteResult({}, await self.read([w.name for w in values], patience_s=patience_s))


@settings(max_examples=30, deadline=None)
@given(stop_after=st.integers(1, 5))  # PROFILE changes 5 of its 7
def test_a_ctrl_c_after_any_write_rolls_every_value_back(stop_after: int) -> None:
    async def scenario() -> tuple[UploadReport, dict[str, tuple[ParamType, float]]]:
        interrupted = asyncio.Event()
        vehicle = SteppingVehicle(dict(BOOT), stop_after, interrupted)
        plan = make_plan(_targets(), await vehicle.read(list(PROFILE), patience_s=1))
        report = await execute_or_roll_back(plan, vehicle, patience_s=1.0,
                                            interrupted=interrupted)
        return report, vehicle.values

    report, values = asyncio.run(scenario())
    n = sum(1 for name, want in PROFILE.items() if BOOT[name][1] != want)
    assert report.result is Result.INTERRUPTED
    assert report.exit_code is ExitCode.INTERRUPTED
    assert f"rolled back {n} of {n}" in report.message
    assert values == BOOT


def test_a_ctrl_c_after_the_upload_says_the_change_was_complete() -> None:
    ctx = Context()
    assert "nothing was written" in ctx.interrupted_message()
    ctx.stage, ctx.result = "done", Result.APPLIED
    assert "the change was complete before the interrupt" in ctx.interrupted_message()
    ctx.result = Result.ROLLED_BACK
    assert "complete" not in ctx.interrupted_message()
