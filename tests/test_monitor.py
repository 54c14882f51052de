"""The monitor: phases inferred from telemetry, conformance warnings, endings and exit codes."""

from __future__ import annotations

from dataclasses import replace
from typing import TypedDict, Unpack

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.errors import ExitCode
from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, Snapshot
from rtlctl.core.groundwatch import GroundWatch
from rtlctl.core.monitor import Monitor, MonitorConfig, MonitorState, Warn
from rtlctl.core.returnlogic import (
    PX4_RULES,
    Airframe,
    Phase,
    Plan,
    ReturnParams,
    Rule,
    plan_return,
)
from tests.replay_support import HOME, replay, snap, synthetic_mc_return


class ConfigChanges(TypedDict, total=False):
    """MonitorConfig's optional fields."""

    real_home: GeoPoint | None
    link_timeout_s: float
    deadline_s: float | None
    fallback: bool
    attached: bool
    terrain: GroundWatch | None


def run(
    plan: Plan, snaps: list[Snapshot], **config: Unpack[ConfigChanges]
) -> tuple[Monitor, list[MonitorState]]:
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME, **config), snaps[0].time_s)
    states = []
    for s in snaps:
        state = monitor.update(s)
        states.append(state)
        if state.outcome is not None:
            break
    return monitor, states


def phases_of(states: list[MonitorState]) -> list[Phase]:
    seen: list[Phase] = []
    for s in states:
        if not seen or seen[-1] is not s.phase:
            seen.append(s.phase)
    return seen


def mc_plan(north: float = 100.0, up: float = 10.0, **params: float) -> Plan:
    values = {"RTL_RETURN_ALT": 30, "RTL_DESCEND_ALT": 10, "RTL_LAND_DELAY": 0, "NAV_ACC_RAD": 2,
              **params}
    return plan_return(
        distance_m=north,
        altitude_m=up,
        params=ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(Rule.PX4_1_16)),
        rule=Rule.PX4_1_16,
    )


# --------------------------------------------------------------------------- real PX4 flights


def test_real_quad_return_phases_and_landing() -> None:
    plan, snaps = replay("quad")
    monitor, states = run(plan, snaps)
    assert phases_of(states) == [Phase.CLIMB, Phase.RETURN, Phase.LAND, Phase.LANDED]
    assert states[-1].outcome is not None and states[-1].outcome.code is ExitCode.OK
    summary = monitor.summary()
    assert summary.cruise_alt_m is not None and abs(summary.cruise_alt_m - 45.0) < 1.0
    assert summary.landing_distance_m is not None and summary.landing_distance_m < 2.0
    assert summary.warnings_seen == ()


def test_real_plane_return_ends_circling_home() -> None:
    plan, snaps = replay("plane")
    _, states = run(plan, snaps)
    assert phases_of(states)[0] is Phase.RETURN
    assert states[-1].phase is Phase.CIRCLING
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.OK and "circling" in outcome.reason
    assert all(not s.warnings for s in states)


def test_real_vtol_return_transitions_and_lands() -> None:
    plan, snaps = replay("vtol")
    _, states = run(plan, snaps)
    phases = phases_of(states)
    assert Phase.TRANSITION in phases and phases[-1] is Phase.LANDED
    assert phases.index(Phase.TRANSITION) < phases.index(Phase.LAND)
    assert states[-1].outcome is not None and states[-1].outcome.code is ExitCode.OK


# --------------------------------------------------------------------------- endings


def test_pilot_takeover_is_exit_5() -> None:
    plan = mc_plan()
    snaps = list(synthetic_mc_return(plan, north0=100, up0=10))
    cut = len(snaps) // 2
    taken = [*snaps[:cut], replace(snaps[cut], flight_mode=FlightMode.POSCTL)]
    _, states = run(plan, taken)
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.PILOT_TOOK_OVER
    assert "POSCTL" in outcome.reason


@pytest.mark.parametrize("mode", [FlightMode.LAND, FlightMode.HOLD, FlightMode.MISSION])
def test_other_mode_change_is_exit_6(mode: FlightMode) -> None:
    plan = mc_plan()
    snaps = list(synthetic_mc_return(plan, north0=100, up0=10))
    _, states = run(plan, [*snaps[:20], replace(snaps[20], flight_mode=mode)])
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.MODE_CHANGED
    assert mode.value in outcome.reason


def test_mode_flip_after_touchdown_is_still_a_landing() -> None:
    """PX4 switches to Hold when it disarms after landing: that is the end, not a mode change."""
    plan = mc_plan(north=20)
    snaps = list(synthetic_mc_return(plan, north0=20, up0=10))
    last = snaps[-1]
    done = replace(last, flight_mode=FlightMode.HOLD, armed=False, time_s=last.time_s + 0.2)
    _, states = run(plan, [*snaps[:-3], done])
    assert states[-1].outcome is not None and states[-1].outcome.code is ExitCode.OK
    assert states[-1].phase is Phase.LANDED


def test_watch_attached_after_the_touchdown_ends_landed_not_mode_changed() -> None:
    """`rtlctl watch` that first hears the vehicle on the ground at home in Return (PX4 is about
    to switch to Hold): the return has ended with a landing, exit 0 — not exit 6 on the Hold."""
    plan = mc_plan(north=0.5, up=0.0)
    ground = [snap(0.0, 0.5, 0, 0, landed=LandedState.ON_GROUND),
              snap(0.2, 0.5, 0, 0, landed=LandedState.ON_GROUND, mode=FlightMode.HOLD)]
    _, states = run(plan, ground, attached=True)
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.OK and "landed" in outcome.reason


def test_landing_far_from_home_is_not_success() -> None:
    plan = mc_plan()
    snaps = [snap(0, 100, 0, 30), snap(1, 60, 0, 30, vel=(-5, 0, 0)),
             snap(2, 60, 0, 0, landed=LandedState.ON_GROUND)]
    _, states = run(plan, snaps)
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.MODE_CHANGED
    assert "not at home" in outcome.reason


def test_link_lost_beyond_timeout_is_exit_7() -> None:
    plan = mc_plan()
    snaps = [snap(0, 100, 0, 30, vel=(-5, 0, 0))]
    snaps += [snap(t, 95, 0, 30, vel=(-5, 0, 0), hb_age=t, connected=t < 3) for t in (2, 4, 8, 11)]
    _, states = run(plan, snaps, link_timeout_s=10.0)
    assert [s.link_lost for s in states] == [False, False, True, True, True]
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.LINK_LOST
    assert "--timeout 10" in outcome.reason


def test_short_link_loss_resumes_and_catches_up() -> None:
    """Stale samples during the loss are ignored; afterwards the phase catches up at once."""
    plan = mc_plan(north=100, up=30)
    snaps = [snap(0, 100, 0, 30, vel=(-5, 0, 0))]
    snaps += [snap(1 + i, 95, 0, 30, vel=(-5, 0, 0), hb_age=3.5 + i) for i in range(5)]
    # Back: it has meanwhile reached home and is landing.
    snaps += [snap(7, 0.5, 0, 20, vel=(0, 0, 1.2))]
    _, states = run(plan, snaps, link_timeout_s=10.0)
    assert any(s.link_lost for s in states)
    assert not states[-1].link_lost
    assert states[-1].phase is Phase.LAND
    assert states[-1].outcome is None


def test_deadline_is_exit_8() -> None:
    plan = mc_plan(north=100, up=30)
    snaps = [snap(t, 100, 0, 30) for t in range(0, 40, 5)]  # hovers in Return, never moves
    _, states = run(plan, snaps, deadline_s=30.0)
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.TIMEOUT


def test_hold_forever_ends_watching_over_home() -> None:
    plan = mc_plan(north=50, up=30, RTL_LAND_DELAY=-1)
    snaps = [snap(0, 50, 0, 30, vel=(-5, 0, 0)), snap(5, 10, 0, 30, vel=(-5, 0, 0)),
             snap(7, 1, 0, 30), snap(12, 1, 0, 20, vel=(0, 0, 1.5)), snap(18, 1, 0, 10.2)]
    _, states = run(plan, snaps)
    assert states[-1].phase is Phase.HOLD
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.OK and "holding" in outcome.reason


def test_hold_with_delay_advances_when_the_vehicle_descends() -> None:
    """With a sim speedup the vehicle's hold is shorter in ground time than RTL_LAND_DELAY."""
    plan = mc_plan(north=5, up=30, RTL_LAND_DELAY=20)
    assert Phase.HOLD in plan.phases
    snaps = [snap(0, 1, 0, 30), snap(1, 1, 0, 10.3), snap(2, 1, 0, 7.5, vel=(0, 0, 0.8))]
    _, states = run(plan, snaps)
    assert phases_of(states)[-2:] == [Phase.HOLD, Phase.LAND]


def test_fallback_takes_phase_from_outside_and_ignores_the_mode() -> None:
    plan = mc_plan()
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME, fallback=True), 0.0)
    s1 = monitor.update(snap(0, 100, 0, 10, mode=FlightMode.OFFBOARD), external_phase=Phase.CLIMB)
    s2 = monitor.update(snap(1, 100, 0, 31, mode=FlightMode.OFFBOARD), external_phase=Phase.RETURN)
    assert (s1.phase, s2.phase) == (Phase.CLIMB, Phase.RETURN)
    assert s2.outcome is None and s2.fallback


# --------------------------------------------------------------------------- conformance


def test_warns_when_cruising_off_the_planned_altitude() -> None:
    plan = mc_plan(north=200, up=30)
    snaps = [snap(t * 0.5, 200 - 2.5 * t, 0, 36, vel=(-5, 0, 0)) for t in range(12)]
    _, states = run(plan, snaps)
    kinds = {k for k, _ in states[-1].warnings}
    assert Warn.OFF_ALTITUDE in kinds
    assert "above the planned 30.0 m" in dict(states[-1].warnings)[Warn.OFF_ALTITUDE]


def test_warns_when_descending_before_home() -> None:
    plan = mc_plan(north=200, up=30)
    snaps = [snap(t * 0.5, 200 - 2.5 * t, 0, 30 - 0.5 * t, vel=(-5, 0, 1.0)) for t in range(8)]
    _, states = run(plan, snaps)
    assert Warn.DESCENDING_EARLY in {k for k, _ in states[-1].warnings}


def test_warns_when_heading_away_from_home() -> None:
    plan = mc_plan(north=200, up=30)
    snaps = [snap(t * 0.5, 200 + 2.5 * t, 0, 30, vel=(5, 0, 0)) for t in range(8)]
    _, states = run(plan, snaps)
    assert Warn.HEADING_AWAY in {k for k, _ in states[-1].warnings}


def test_a_plane_gets_time_to_turn_around() -> None:
    values = {"RTL_RETURN_ALT": 45, "RTL_LAND_DELAY": -1, "NAV_ACC_RAD": 10}
    plan = plan_return(
        distance_m=400, altitude_m=45, airframe=Airframe.FW, rule=Rule.PX4_1_16,
        params=ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(Rule.PX4_1_16)),
    )
    snaps = [snap(t, 400 + 5 * t, 0, 45, vel=(14, 0, 0)) for t in range(10)]
    _, states = run(plan, snaps)
    assert not states[-1].warnings


def test_ideal_flight_has_no_warnings_and_counts_status_texts() -> None:
    plan = mc_plan(north=80, up=12)
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME), 0.0)
    monitor.add_text("RTL: start return at 518 m (30 m above destination)", 0.1)
    state = None
    for s in synthetic_mc_return(plan, north0=80, up0=12):
        state = monitor.update(s)
        assert not state.warnings
    assert state is not None and state.texts_total == 1 and state.outcome is not None
    assert state.outcome.code is ExitCode.OK


# --------------------------------------------------------------------------- properties


@settings(max_examples=40, deadline=None)
@given(
    north=st.floats(min_value=3, max_value=400),
    up=st.floats(min_value=2, max_value=90),
    ret=st.floats(min_value=5, max_value=80),
    cone=st.sampled_from([0, 25, 45, 65, 80, 90]),
    rule=st.sampled_from(PX4_RULES),
)
def test_ideal_multicopter_flight_passes_the_planned_phases_in_order(
    north: float, up: float, ret: float, cone: int, rule: Rule
) -> None:
    values = {"RTL_RETURN_ALT": ret, "RTL_DESCEND_ALT": 10, "RTL_LAND_DELAY": 0,
              "RTL_CONE_ANG": cone, "NAV_ACC_RAD": 2, "RTL_MIN_DIST": 10}
    plan = plan_return(
        distance_m=north, altitude_m=up, rule=rule,
        params=ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(rule)),
    )
    _, states = run(plan, list(synthetic_mc_return(plan, north0=north, up0=up)))
    seen = phases_of(states)
    order = list(plan.phases)
    assert all(p in order for p in seen)
    assert [order.index(p) for p in seen] == sorted(order.index(p) for p in seen)
    assert seen[-1] is Phase.LANDED
    assert states[-1].outcome is not None and states[-1].outcome.code is ExitCode.OK


def _arducopter_plan(final_alt_m: float) -> Plan:
    from rtlctl.core.arducopter_rtl import ArduCopterParams, plan_return

    params = ArduCopterParams(final_alt_m=final_alt_m)
    return plan_return(distance_m=100.0, altitude_m=20.0, params=params)


def test_arducopter_rtl_alt_final_ends_holding_at_it_exit_0() -> None:
    plan = _arducopter_plan(5.0)
    snaps = [snap(0.0, 100.0, 0.0, 20.0), snap(10.0, 0.0, 0.0, 20.0),
             *[snap(16.0 + i, 0.0, 0.0, 20.0 - 3 * i) for i in range(5)],
             snap(21.0, 0.0, 0.0, 5.1), snap(22.0, 0.0, 0.0, 5.0)]
    _, states = run(plan, snaps)
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.OK
    assert "holding at 5 m" in outcome.reason and "RTL_ALT_FINAL" in outcome.reason


def test_arducopter_watch_attached_while_already_hovering_at_the_end() -> None:
    """`rtlctl watch` (or a slow start) first sees the vehicle hovering at RTL_ALT_FINAL over
    home: that is the end, not a climb that never comes."""
    plan = _arducopter_plan(5.0)
    _, states = run(plan, [snap(0.0, 0.0, 0.0, 5.0), snap(1.0, 0.0, 0.0, 5.0)])
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.OK
    assert "holding at 5 m" in outcome.reason
