"""Pure fleet logic: selection, duplicate-source verdicts, per-vehicle outcomes, fleet layout."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Sequence

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtlctl.base.duplicates import SourceWatch, duplicate_message
from rtlctl.base.errors import ExitCode, NoVehicleError, RefusedError, UsageError
from rtlctl.base.fleetrun import SEVERITY, most_serious, run_per_vehicle
from rtlctl.base.selection import Selection, choose, is_fleet
from rtlctl.sim.config import SimConfig
from rtlctl.sim.fleet import (
    home_offset_m,
    parse_spread,
    spread_starts,
    vehicle_configs,
)

URL = "udpin://127.0.0.1:14540"
ids = st.integers(min_value=1, max_value=255)


# ---------------------------------------------------------------- selection
def test_one_vehicle_without_flags_is_used_as_is() -> None:
    assert choose(Selection(), [7], URL) == (7,)


def test_several_without_flags_is_a_usage_error_listing_them() -> None:
    with pytest.raises(UsageError, match=r"system ids 1, 2, 5\).*--sysid N.*--all"):
        choose(Selection(), [5, 1, 2], URL)


def test_missing_sysid_is_no_vehicle_naming_who_answered() -> None:
    with pytest.raises(NoVehicleError, match=r"system 9 not heard.*answered are 1, 2"):
        choose(Selection.of([9]), [1, 2], URL)


def test_bad_selections_are_usage_errors() -> None:
    with pytest.raises(UsageError, match=r"1\.\.255"):
        Selection.of([0])
    with pytest.raises(UsageError, match="give one of them"):
        Selection.of([1], True)


@given(st.sets(ids, min_size=1, max_size=30))
def test_all_takes_everyone_in_order(heard: set[int]) -> None:
    assert choose(Selection(all=True), heard, URL) == tuple(sorted(heard))


@given(st.sets(ids, min_size=1, max_size=30), st.data())
def test_sysids_keep_the_order_given(heard: set[int], data: st.DataObject) -> None:
    wanted = data.draw(st.lists(st.sampled_from(sorted(heard)), min_size=1, unique=True))
    assert choose(Selection.of(wanted), heard, URL) == tuple(wanted)
    assert is_fleet(Selection.of(wanted)) == (len(wanted) > 1)


# ---------------------------------------------------------------- duplicate sources
def _feed(watch: SourceWatch, boot_ms: list[int]) -> None:
    for t in boot_ms:
        watch.clock_sample("ATTITUDE", t)


@given(st.lists(st.integers(0, 10**7), max_size=60, unique=True), st.integers(0, 10**6))
def test_one_source_is_never_a_duplicate_even_across_one_reboot(
    times: list[int], reboot_at: int
) -> None:
    ordered = sorted(times)
    watch = SourceWatch(1)
    # One reboot: the clock resets and climbs again, but never back past the clock it left
    # within one listen window (that would take as long as the old clock had run, plus a boot).
    after = [t + 1 for t in ordered[:5] if not ordered or t + 1 < ordered[-1]]
    _feed(watch, [*ordered, 0, *after])
    for k in range(5):
        watch.heartbeat(k * 1.0 + reboot_at * 1e-6)
    assert watch.cause() is None


@given(
    st.integers(0, 10**6),
    st.integers(100, 10**6) | st.integers(-(10**6), 0),
    st.integers(5, 40),
    st.floats(0.0, 0.099),
)
def test_two_interleaved_sources_are_a_duplicate(
    boot_a: int, offset_ms: int, n: int, phase_s: float
) -> None:
    """Two autopilots at 10 Hz, merged by arrival time. The one blind spot, by construction:
    a second clock 0-100 ms behind the first that also arrives 0-100 ms after it reads as one
    20 Hz source (there the doubled HEARTBEAT rate has to tell)."""
    a = [(k * 0.1, boot_a + 100 * k) for k in range(n)]
    b = [(k * 0.1 + phase_s, boot_a + offset_ms + 100 * k) for k in range(n)]
    watch = SourceWatch(1)
    _feed(watch, [t for _arr, t in sorted(a + b)])
    assert watch.cause() is not None


def test_a_loop_repeats_every_message_and_is_a_duplicate() -> None:
    watch = SourceWatch(3)
    _feed(watch, [t for t in range(0, 1000, 100) for _twice in (0, 1)])
    cause = watch.cause()
    assert cause is not None and "repeated" in cause
    line = duplicate_message(3, cause, URL)
    assert "system id 3" in line and "MAV_SYS_ID" in line and "nothing was sent" in line


def test_doubled_heartbeats_alone_are_a_duplicate() -> None:
    watch = SourceWatch(1)
    for k in range(3):
        watch.heartbeat(k * 1.0)
        watch.heartbeat(k * 1.0 + 0.02)
    assert "HEARTBEAT" in (watch.cause() or "")


# ---------------------------------------------------------------- per-vehicle outcomes
@given(st.lists(st.sampled_from(list(ExitCode)), max_size=20))
def test_most_serious_is_the_first_in_the_severity_order(codes: list[ExitCode]) -> None:
    worst = most_serious(codes)
    assert worst in codes or (not codes and worst is ExitCode.OK)
    assert all(SEVERITY.index(worst) <= SEVERITY.index(c) for c in codes)


def test_refused_outranks_ok_and_link_lost_outranks_refused() -> None:
    assert most_serious([0, 4, 0]) is ExitCode.REFUSED
    assert most_serious([4, 7]) is ExitCode.LINK_LOST


class _V:
    def __init__(self, sysid: int) -> None:
        self.sysid = sysid


def test_run_per_vehicle_keeps_each_error_to_its_vehicle() -> None:
    async def work(v: _V) -> int:
        await asyncio.sleep(0.01 * (5 - v.sysid))
        if v.sysid == 3:
            raise RefusedError("no")
        return v.sysid * 10

    out = asyncio.run(run_per_vehicle([_V(k) for k in range(1, 5)], work))
    assert [o.sysid for o in out] == [1, 2, 3, 4]
    assert [o.value for o in out] == [10, 20, None, 40]
    assert out[2].exit_code is ExitCode.REFUSED and out[0].exit_code is ExitCode.OK


# ---------------------------------------------------------------- fleet layout (sim)
def test_vehicle_configs_give_ids_homes_and_own_seeds() -> None:
    cfgs = vehicle_configs(SimConfig(sysid=4), 6, starts=[(10, 0, 20)])
    assert [c.sysid for c in cfgs] == [4, 5, 6, 7, 8, 9]
    assert all(c.start == (10, 0, 20) for c in cfgs)
    assert len({c.home for c in cfgs}) == 6 and len({c.seed for c in cfgs}) == 6


@given(st.integers(0, 249), st.integers(0, 249))
def test_homes_are_a_few_metres_apart_and_distinct(i: int, j: int) -> None:
    (ni, ei), (nj, ej) = home_offset_m(i), home_offset_m(j)
    d = math.hypot(ni - nj, ei - ej)
    assert (d >= 5.0) if i != j else d == 0


@given(st.integers(1, 40), st.integers(0, 1000), st.floats(1, 2000))
def test_random_spread_stays_within_its_radius(n: int, seed: int, radius: float) -> None:
    starts = spread_starts(parse_spread(f"random:{radius}"), n, seed)
    assert len(starts) == n
    assert all(math.hypot(s[0], s[1]) <= radius + 0.1 and 20 <= s[2] <= 40 for s in starts)
    assert starts == spread_starts(parse_spread(f"random:{radius}"), n, seed)


@pytest.mark.parametrize(
    ("count", "starts", "message"),
    [
        (0, (), "1..250"),
        (3, [(0, 0, 1), (0, 0, 2)], "given 2 times for 3"),
        (300, (), "1..250"),
    ],
)
def test_bad_fleet_options_name_the_option(
    count: int, starts: Sequence[tuple[float, float, float]], message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        vehicle_configs(SimConfig(), count, starts)


def test_bad_spread_names_the_forms() -> None:
    for text in ("random", "grid:3", "random:-1", "random:x"):
        with pytest.raises(ValueError, match="random:RADIUS_M"):
            parse_spread(text)


# ---------------------------------------------------------------- one confirmation for a fleet
def test_the_fleet_is_asked_once_after_every_vehicle_planned_or_left() -> None:
    from rtlctl.params.fleet import PlannedChange, _ConfirmOnce
    from rtlctl.params.session import Context
    from rtlctl.params.upload import Plan

    asked: list[list[int]] = []

    async def confirm_all(planned: Sequence[PlannedChange]) -> bool:
        asked.append([sysid for sysid, _plan, _ctx in planned])
        return False

    async def scenario() -> list[bool]:
        gate = _ConfirmOnce(3, confirm_all)

        async def vehicle(sysid: int, delay_s: float) -> bool:
            await asyncio.sleep(delay_s)
            return await gate.confirm(sysid, Plan(()), Context())

        async def leaver() -> bool:
            await asyncio.sleep(0.03)
            gate.leave()  # nothing to write, or stopped before the question
            return True

        return list(await asyncio.gather(vehicle(2, 0.02), vehicle(1, 0.0), leaver()))

    assert asyncio.run(scenario()) == [False, False, True]
    assert asked == [[1, 2]]


def test_identical_changes_share_one_table() -> None:
    from rtlctl.base.paramcodec import ParamType
    from rtlctl.cli.params_fleet import same_changes
    from rtlctl.params.session import Context
    from rtlctl.params.upload import Plan, PlanRow

    def plan(old: float) -> Plan:
        return Plan((PlanRow("RTL_RETURN_ALT", ParamType.FLOAT, "m", old, 40.0, "file"),))

    groups = same_changes([(1, plan(30), Context()), (2, plan(35), Context()),
                           (3, plan(30), Context())])
    assert [g[0] for g in groups] == [[1, 3], [2]]


def test_every_exit_code_is_ranked() -> None:
    assert set(SEVERITY) == set(ExitCode)


@given(st.integers(1000, 10**7), st.integers(1, 10**6), st.booleans())
def test_two_interleaved_clocks_are_a_verdict_within_three_messages(
    start_ms: int, offset_ms: int, b_first: bool
) -> None:
    """A B A (or B A B): the clock steps back and then climbs past where it stepped from."""
    low, high = start_ms, start_ms + offset_ms
    # whichever source is heard first, the merged stream steps back once and climbs past
    order = [high, low, high + 100] if b_first else [low - 1, high, low, high + 100]
    watch = SourceWatch(1)
    _feed(watch, order)
    assert watch.cause() is not None


@given(st.lists(st.integers(0, 10**7), min_size=3, max_size=30, unique=True), st.booleans())
def test_a_loop_doubling_every_message_is_a_verdict_within_five_messages(
    times: list[int], first_copy_missed: bool
) -> None:
    a, b, c = sorted(times)[:3]
    watch = SourceWatch(1)
    _feed(watch, [a, b, b, c, c] if first_copy_missed else [a, a, b, b])
    assert watch.cause() is not None and watch.judged()


@given(st.lists(st.integers(0, 10**7), min_size=5, max_size=60, unique=True))
def test_one_clean_clock_is_judged_after_five_on_a_stream_and_eight_in_all(
    times: list[int],
) -> None:
    ordered = sorted(times)
    watch = SourceWatch(1)
    _feed(watch, ordered[:4])
    for t in ordered[:4]:
        watch.clock_sample("GLOBAL_POSITION_INT", t)
    assert not watch.judged()  # eight in all, but no stream has five
    watch.clock_sample("ATTITUDE", ordered[4])
    assert watch.judged() and watch.cause() is None


def test_a_step_back_keeps_the_clock_unjudged_until_explained() -> None:
    watch = SourceWatch(1)
    _feed(watch, [5000, 5100, 5200, 5300, 5400, 40, 140])  # a reboot, or a second source
    for t in range(8):
        watch.clock_sample("GLOBAL_POSITION_INT", 5000 + t)
    assert not watch.judged() and watch.cause() is None
    watch.clock_sample("ATTITUDE", 5500)  # back above where it stepped from: two clocks
    assert watch.cause() is not None and watch.judged()


def test_one_repeat_is_not_a_verdict() -> None:
    """ArduPilot stamps the millisecond a message leaves: a requested and a streamed ATTITUDE
    may share one."""
    watch = SourceWatch(1)
    _feed(watch, [1000, 1000, 1100, 1200, 1300, 1400])
    for t in range(4):
        watch.clock_sample("GLOBAL_POSITION_INT", 1000 + t)
    assert watch.cause() is None and watch.judged()
