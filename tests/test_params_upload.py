"""The all-or-nothing upload's decisions, against in-memory vehicles (no network).

The property that matters: whatever the vehicle refuses or the link drops, the report never
claims a value the vehicle does not hold, and a failed upload leaves every value as it was
whenever the link allows knowing it.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import Sequence
from dataclasses import dataclass, field

from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.errors import ExitCode
from rtlctl.base.paramcodec import ParamType
from rtlctl.core.catalogue import spec_for
from rtlctl.core.settings import Target
from rtlctl.params.upload import (
    Outcome,
    Plan,
    Result,
    UploadReport,
    WireValue,
    WriteResult,
    dry_run_report,
    execute,
    make_plan,
)
from rtlctl.params.validate import values_match

F, INT = ParamType.FLOAT, ParamType.INT32


@dataclass
class FakeVehicle:
    values: dict[str, tuple[ParamType, float]]
    refuse: set[str] = field(default_factory=set)  # always echo the old value
    refuse_once: set[str] = field(default_factory=set)
    loss: float = 0.0
    cut_after: int | None = None  # messages through before the link dies for good
    rng: random.Random = field(default_factory=lambda: random.Random(1))
    messages: int = 0
    sets: int = 0

    def _through(self) -> bool:
        self.messages += 1
        if self.cut_after is not None and self.messages > self.cut_after:
            return False
        return self.rng.random() >= self.loss


@dataclass
class FakeTransport:
    v: FakeVehicle
    attempts: int = 6  # what "patience" buys in this fake

    async def read(self, names: Sequence[str], *, patience_s: float) -> dict[str, WireValue]:
        out: dict[str, WireValue] = {}
        for _ in range(self.attempts):
            for n in names:
                if n in out or n not in self.v.values:
                    continue
                if self.v._through() and self.v._through():
                    t, val = self.v.values[n]
                    out[n] = WireValue(n, t, val)
        return out

    async def write(self, values: Sequence[WireValue], *, patience_s: float) -> WriteResult:
        out: dict[str, WireValue] = {}
        for _ in range(self.attempts):
            for w in values:
                if w.name in out or w.name not in self.v.values:
                    continue
                if not self.v._through():
                    continue
                t, _ = self.v.values[w.name]
                self.v.sets += 1
                if w.name in self.v.refuse or w.name in self.v.refuse_once:
                    self.v.refuse_once.discard(w.name)
                elif w.type is t:
                    self.v.values[w.name] = (t, float(w.value))
                if self.v._through():
                    t, now = self.v.values[w.name]
                    out[w.name] = WireValue(w.name, t, now)
        readback = await self.read([n for n in out], patience_s=patience_s)
        return WriteResult(out, readback)


def _target(name: str, value: float) -> Target:
    spec = spec_for(name)
    assert spec is not None
    v: int | float = int(value) if spec.type is INT else float(value)
    return Target(name, spec.type, v, "--set", spec)


BOOT = {
    "RTL_RETURN_ALT": (F, 30.0),
    "RTL_DESCEND_ALT": (F, 10.0),
    "RTL_LAND_DELAY": (F, 0.0),
    "RTL_MIN_DIST": (F, 10.0),
    "RTL_CONE_ANG": (INT, 45.0),
    "COM_RC_OVERRIDE": (INT, 1.0),
    "NAV_LOITER_RAD": (F, 80.0),
}
PROFILE = {
    "RTL_RETURN_ALT": 40.0,
    "RTL_DESCEND_ALT": 15.0,
    "RTL_LAND_DELAY": 2.0,
    "RTL_MIN_DIST": 10.0,  # unchanged
    "RTL_CONE_ANG": 25,
    "COM_RC_OVERRIDE": 1,  # unchanged
    "NAV_LOITER_RAD": 60.0,
}


def _run(v: FakeVehicle, targets: list[Target], attempts: int = 6) -> tuple[Plan, UploadReport]:
    current = asyncio.run(FakeTransport(v, attempts=50).read([t.name for t in targets],
                                                              patience_s=1))
    plan = make_plan(targets, current)
    report = asyncio.run(execute(plan, FakeTransport(v, attempts), patience_s=1.0))
    return plan, report


def _targets(profile: dict[str, float] = PROFILE) -> list[Target]:
    return [_target(n, x) for n, x in profile.items()]


def test_clean_upload_writes_only_changes_and_verifies() -> None:
    v = FakeVehicle(dict(BOOT))
    _, report = _run(v, _targets())
    assert report.result is Result.APPLIED and report.exit_code is ExitCode.OK
    assert {r.name: r.outcome for r in report.rows}["RTL_MIN_DIST"] is Outcome.UNCHANGED
    assert report.by_outcome(Outcome.WRITTEN) == [
        "RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY", "RTL_CONE_ANG", "NAV_LOITER_RAD"
    ]
    assert v.sets == 5
    for name, x in PROFILE.items():
        assert v.values[name][1] == x


def test_nothing_to_do_sends_nothing() -> None:
    v = FakeVehicle({n: (t, float(PROFILE[n])) for n, (t, _) in BOOT.items()})
    _, report = _run(v, _targets())
    assert report.result is Result.NO_CHANGE and report.ok
    assert v.sets == 0


def test_refused_parameter_rolls_back_everything() -> None:
    v = FakeVehicle(dict(BOOT), refuse={"RTL_CONE_ANG"})
    _, report = _run(v, _targets())
    assert report.result is Result.ROLLED_BACK
    assert report.exit_code is ExitCode.REFUSED
    assert "RTL_CONE_ANG" in report.message
    assert report.by_outcome(Outcome.REFUSED) == ["RTL_CONE_ANG"]
    assert set(report.by_outcome(Outcome.ROLLED_BACK)) == {
        "RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY", "NAV_LOITER_RAD"
    }
    assert v.values == BOOT


def test_link_cut_reports_known_and_unknown() -> None:
    v = FakeVehicle(dict(BOOT), cut_after=14 + 3)  # plan read (14 msgs) then 3 more
    _, report = _run(v, _targets())
    assert report.result is Result.LINK_LOST
    assert report.exit_code is ExitCode.LINK_LOST
    assert "unknown" in report.message
    assert report.by_outcome(Outcome.WRITTEN) == []  # nothing was read back
    assert report.by_outcome(Outcome.UNKNOWN)


def test_skipped_parameter_is_not_written() -> None:
    boot = dict(BOOT)
    del boot["NAV_LOITER_RAD"]
    v = FakeVehicle(boot)
    _, report = _run(v, _targets())
    assert report.ok
    assert report.by_outcome(Outcome.SKIPPED) == ["NAV_LOITER_RAD"]


def test_dry_run_writes_nothing() -> None:
    v = FakeVehicle(dict(BOOT))
    current = asyncio.run(FakeTransport(v).read(list(PROFILE), patience_s=1))
    report = dry_run_report(make_plan(_targets(), current))
    assert report.result is Result.DRY_RUN and v.sets == 0
    assert len(report.by_outcome(Outcome.WOULD_WRITE)) == 5


@settings(max_examples=150, deadline=None)
@given(
    loss=st.sampled_from([0.0, 0.1, 0.3, 0.6]),
    refuse=st.sets(st.sampled_from(sorted(PROFILE))),
    refuse_once=st.sets(st.sampled_from(sorted(PROFILE))),
    cut_after=st.one_of(st.none(), st.integers(0, 60)),
    seed=st.integers(0, 10_000),
    attempts=st.integers(1, 6),
)
def test_report_never_claims_what_the_vehicle_does_not_hold(
    loss: float, refuse: set[str], refuse_once: set[str], cut_after: int | None, seed: int,
    attempts: int,
) -> None:
    v = FakeVehicle(dict(BOOT), refuse=refuse, refuse_once=refuse_once, loss=loss,
                    cut_after=cut_after, rng=random.Random(seed))
    plan, report = _run(v, _targets(), attempts)
    old = {r.name: r.old for r in plan.rows}
    for row in report.rows:
        held = v.values[row.name][1]
        t = row.type
        if row.outcome is Outcome.WRITTEN:
            assert values_match(t, held, row.new)
        if row.outcome in (Outcome.ROLLED_BACK, Outcome.NOT_WRITTEN, Outcome.UNCHANGED):
            before = old[row.name]
            assert before is not None
            assert values_match(t, held, before)
        if row.final is not None and row.outcome is not Outcome.REFUSED:
            assert values_match(t, held, row.final)
    if report.ok:
        assert report.result in (Result.APPLIED, Result.NO_CHANGE)
        for row in report.rows:
            if row.outcome is not Outcome.SKIPPED:
                assert values_match(row.type, v.values[row.name][1], row.new)
    if report.result is Result.ROLLED_BACK:
        for row in report.rows:
            before = old[row.name]
            assert before is not None  # a None here would fail values_match too
            assert values_match(row.type, v.values[row.name][1], before)
        assert report.exit_code is ExitCode.REFUSED
    if report.result in (Result.LINK_LOST,):
        assert report.exit_code is ExitCode.LINK_LOST
