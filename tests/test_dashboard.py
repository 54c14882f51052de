"""The dashboard's views: every field on the Live panel, the 80×24 fit, plain and JSON lines."""

from __future__ import annotations

import json
from dataclasses import replace

from rich.console import Console

from rtlctl.core.monitor import Monitor, MonitorConfig, MonitorState
from rtlctl.core.returnlogic import Phase, Plan, ReturnParams, Rule, plan_return
from rtlctl.ui.dashboard import (
    FALLBACK_BANNER,
    Context,
    LineEmitter,
    plan_record,
    render,
    summary_lines,
    summary_record,
)
from tests.replay_support import HOME, replay, snap, synthetic_mc_return

TERMINAL_ROWS = 24  # the README's promise: the Live view fits 80×24, at one height

def _plan() -> Plan:
    values = {"RTL_RETURN_ALT": 30, "RTL_DESCEND_ALT": 10, "RTL_LAND_DELAY": 0, "NAV_ACC_RAD": 2}
    return plan_return(
        distance_m=100, altitude_m=10, rule=Rule.PX4_1_16,
        params=ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(Rule.PX4_1_16)),
    )


def mid_return_state(fallback: bool = False) -> tuple[Context, MonitorState]:
    plan = _plan()
    ctx = Context(plan=plan, vehicle="quad · PX4 1.16.0", rule_source="PX4 1.16.0",
                  fallback=fallback)
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME, fallback=ctx.fallback), 0.0)
    monitor.add_text("RTL: start return at 518 m (30 m above destination)", 0.2)
    state = None
    for i, s in enumerate(synthetic_mc_return(plan, north0=100, up0=10)):
        state = monitor.update(s)
        if i == 60:
            break
    assert state is not None
    return ctx, state


def screen(renderable: object) -> tuple[str, int]:
    console = Console(record=True, width=80, height=24, color_system=None, force_terminal=True)
    console.print(renderable)
    text = console.export_text()
    return text, len(text.rstrip("\n").split("\n"))


def test_live_panel_shows_every_field_and_fits_80x24() -> None:
    ctx, state = mid_return_state()
    text, height = screen(render(ctx, state))
    assert height <= 24
    assert all(len(line) <= 80 for line in text.split("\n"))
    for field in (
        "Mode", "RETURN",  # flight mode and phase
        "Phase", "CLIMB › [RETURN] › LAND › LANDED",
        "Altitude", "target 30.0 m",
        "Home", "ETA",  # distance and time to home
        "ground", "vert",  # ground and vertical speed
        "Battery", "80 %", "15.9 V",
        "GPS", "3D fix · 12 sats",
        "Link", "HB 0.3 s", "loss 0 %",
        "Plan  30.0 m", "PX4 ≥ v1.16",  # planned return altitude and the rule
        "└home",  # the profile chart's axis
        "RTL: start return at 518 m",  # STATUSTEXT
        "native PX4 Return",
    ):
        assert field in text, field
    assert "◆" in text and "·" in text  # where it is, and the plan


def test_fallback_is_marked() -> None:
    ctx, state = mid_return_state(fallback=True)
    text, _ = screen(render(ctx, state))
    assert FALLBACK_BANNER in text


def test_link_lost_is_shown_with_its_age() -> None:
    ctx, state = mid_return_state()
    lost = replace(state, link_lost=True, link_age_s=5.2)
    text, _ = screen(render(ctx, lost))
    assert "LINK LOST 5 s" in text


def test_panel_height_does_not_change_between_updates() -> None:
    """A constant height is what lets rich's Live redraw in place without flicker."""
    plan = _plan()
    ctx = Context(plan=plan, vehicle="quad", rule_source="--rule")
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME), 0.0)
    heights = set()
    for i, s in enumerate(synthetic_mc_return(plan, north0=100, up0=10)):
        if i % 25 == 0:
            monitor.add_text(f"message {i} " + "x" * 120, s.time_s)
        heights.add(screen(render(ctx, monitor.update(s)))[1])
    # the spec: one height, and it fits an 80×24 terminal
    assert len(heights) == 1 and max(heights) <= TERMINAL_ROWS


def test_real_flight_renders_at_every_phase() -> None:
    plan, snaps = replay("vtol")
    ctx = Context(plan=plan, vehicle="standard VTOL", rule_source="PX4 1.16.0")
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME), snaps[0].time_s)
    heights = set()
    for s in snaps:
        state = monitor.update(s)
        if state.phase_changed:
            text, height = screen(render(ctx, state))
            heights.add(height)
            assert f"[{state.phase.value}]" in text
    assert len(heights) == 1 and max(heights) <= TERMINAL_ROWS


def test_plain_lines_phase_changes_and_every_five_seconds() -> None:
    plan = _plan()
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME), 0.0)
    emitter = LineEmitter(as_json=False)
    lines: list[str] = []
    for s in synthetic_mc_return(plan, north0=100, up0=10):
        if abs(s.time_s - 3.0) < 1e-6:
            monitor.add_text("RTL: climb", s.time_s)
        lines += emitter.lines(monitor.update(s))
    phase_lines = [ln for ln in lines if " phase " in ln]
    assert len(phase_lines) == 4  # CLIMB, RETURN, LAND, LANDED
    assert "phase CLIMB → RETURN" in phase_lines[1]
    assert any("message: RTL: climb" in ln for ln in lines)
    status = [ln for ln in lines if " phase " not in ln and "message" not in ln]
    duration = monitor.summary().duration_s
    assert len(status) >= int(duration / 5) - 4  # one every 5 s besides the phase lines
    assert all("alt " in ln and "home " in ln and "link " in ln for ln in status)


def test_json_lines_schema() -> None:
    plan = _plan()
    ctx = Context(plan=plan, vehicle="quad", rule_source="PX4 1.16.0")
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME), 0.0)
    emitter = LineEmitter(as_json=True)
    records = [plan_record(ctx)]
    for s in synthetic_mc_return(plan, north0=100, up0=10):
        records += [json.loads(line) for line in emitter.lines(monitor.update(s))]
    records.append(summary_record(monitor.summary()))
    assert records[0]["event"] == "start" and records[0]["planned_return_alt_m"] == 30.0
    assert records[0]["phases"] == ["CLIMB", "RETURN", "LAND", "LANDED"]
    statuses = [r for r in records if r["event"] in ("phase", "status")]
    keys = {
        "t_s", "phase", "mode", "alt_m", "target_alt_m", "distance_m", "ground_speed_m_s",
        "climb_m_s", "eta_home_s", "progress", "battery_percent", "gps_fix_type", "satellites",
        "heartbeat_age_s", "link_loss_percent", "link_lost", "warnings", "fallback",
    }
    assert all(keys <= set(r) for r in statuses)
    assert [r["phase"] for r in records if r["event"] == "phase"] == [
        "CLIMB", "RETURN", "LAND", "LANDED"]
    summary = records[-1]
    assert summary["event"] == "summary" and summary["exit_code"] == 0
    assert abs(summary["cruise_error_m"]) < 1.0 and summary["landing_distance_m"] < 1.0
    assert summary["peak_alt_m"] == 30.0


def test_json_lines_report_link_loss_and_recovery() -> None:
    plan = _plan()
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME), 0.0)
    emitter = LineEmitter(as_json=True)
    events = []
    for t, age in ((0, 0.2), (1, 3.5), (2, 4.5), (3, 0.1)):
        state = monitor.update(snap(t, 100, 0, 30, vel=(-5, 0, 0), hb_age=age))
        events += [json.loads(x)["event"] for x in emitter.lines(state)]
    assert events.count("link_lost") == 1 and events.count("link_back") == 1


def test_summary_text() -> None:
    plan = _plan()
    monitor = Monitor(MonitorConfig(plan=plan, home=HOME), 0.0)
    for s in synthetic_mc_return(plan, north0=100, up0=10):
        monitor.update(s)
    text = "\n".join(summary_lines(monitor.summary()))
    for part in ("landed", "exit 0", "duration", "peak altitude 30.0 m", "cruise altitude 30.0 m",
                 "plan 30.0 m", "landing distance from home", "final phase LANDED"):
        assert part in text, part
    assert monitor.summary().final_phase is Phase.LANDED
