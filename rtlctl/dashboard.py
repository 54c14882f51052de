"""What the crew sees while a return flies: rich renderables, plain lines, JSON lines, a summary.

Data and rendering are separate (as in rich/textual): the monitor produces a `MonitorState` of
plain numbers; this module only turns one into text. Nothing here reads a clock, a terminal or a
vehicle, so every view is tested by rendering it into a recording Console.

The Live view has a fixed height (22 lines, 80 columns) so that rich redraws it in place without
flicker or scrolling on an 80×24 terminal.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from typing import Any

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from rtlctl.monitor import MonitorState, Summary, Warn
from rtlctl.planning import profile_points
from rtlctl.returnlogic import Phase, Plan
from rtlctl.snapshot import Snapshot

WIDTH = 80
CHART_ROWS = 7
TEXT_ROWS = 4
STATUS_EVERY_S = 5.0
FALLBACK_BANNER = "FALLBACK — rtlctl is flying"

_GPS_FIX = {0: "no GPS", 1: "no fix", 2: "2D fix", 3: "3D fix", 4: "DGPS", 5: "RTK float", 6: "RTK"}


@dataclass(frozen=True)
class Context:
    """What stays fixed while watching: the plan and where it came from."""

    plan: Plan
    vehicle: str  # "quad · PX4 1.16.0"
    rule_source: str  # why this rule ("PX4 1.16.0", "--rule")
    fallback: bool = False
    attached: bool = False  # `rtlctl watch`: plan made mid-flight
    fallback_reason: str = ""  # why rtlctl flies (UNSUPPORTED, never engaged, --fallback force)


# --------------------------------------------------------------------------- formatting helpers


def _num(value: float | None, fmt: str = ".1f", unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "—"
    text = f"{value:{fmt}}"
    if text.lstrip("+-").strip("0.") == "":  # -0.0 and +0.0 read as 0.0
        text = f"{0.0:{fmt.lstrip('+')}}"
    return f"{text}{unit}"


def _duration(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "—"
    s = max(0, round(seconds))
    return f"{s // 60}:{s % 60:02d}" if s >= 60 else f"{s} s"


def gps_text(snap: Snapshot) -> str:
    return f"{_GPS_FIX.get(snap.gps_fix_type, f'fix {snap.gps_fix_type}')} · {snap.satellites} sats"


def link_text(state: MonitorState) -> str:
    if state.link_lost:
        return f"LINK LOST {_num(state.link_age_s, '.0f', ' s')}"
    loss = state.snapshot.link_loss_percent
    return f"HB {_num(state.link_age_s, '.1f', ' s')} · loss {_num(loss, '.0f', ' %')}"


def battery_text(snap: Snapshot) -> str:
    if snap.battery_percent is None and snap.battery_voltage_v is None:
        return "—"
    return f"{_num(snap.battery_percent, '.0f', ' %')} {_num(snap.battery_voltage_v, '.1f', ' V')}"


def phase_chain(plan: Plan, current: Phase) -> str:
    """CLIMB › RETURN › [LAND] › LANDED, the current phase bracketed."""
    phases = list(plan.phases)
    if current not in phases:
        phases.append(current)
    return " › ".join(f"[{p.value}]" if p is current else p.value for p in phases)


def plan_text(ctx: Context) -> str:
    plan = ctx.plan
    decision = plan.return_altitude
    return f"{plan.return_alt_m:.1f} m — {decision.case.value} ({plan.rule.label})"


# --------------------------------------------------------------------------- profile chart


def profile_chart(
    plan: Plan,
    flown: tuple[tuple[float, float], ...],
    width: int = WIDTH - 12,
    rows: int = CHART_ROWS,
) -> list[str]:
    """Altitude (up) against distance from home (home at the left) as text rows.

    '·' the planned path, '•' the path flown so far, '◆' where the vehicle is now.
    """
    planned = profile_points(plan)
    x_max = max([plan.distance_m, *(d for d, _ in flown), 1.0]) * 1.05
    y_max = max([plan.return_alt_m, *(a for _, a in planned), *(a for _, a in flown), 1.0]) * 1.1
    grid = [[" "] * width for _ in range(rows)]

    def cell(d: float, a: float) -> tuple[int, int]:
        col = min(width - 1, max(0, round(d / x_max * (width - 1))))
        row = min(rows - 1, max(0, round((1.0 - a / y_max) * (rows - 1))))
        return row, col

    for (d0, a0), (d1, a1) in itertools.pairwise(planned):
        steps = max(2, 2 * width)
        for i in range(steps + 1):
            f = i / steps
            r, c = cell(d0 + (d1 - d0) * f, a0 + (a1 - a0) * f)
            grid[r][c] = "·"
    for d, a in flown:
        r, c = cell(d, a)
        grid[r][c] = "•"
    if flown:
        r, c = cell(*flown[-1])
        grid[r][c] = "◆"
    label_w = 6
    lines = []
    for i, row in enumerate(grid):
        if i == 0:
            label = f"{y_max:.0f} m"
        elif i == rows - 1:
            label = "0"
        else:
            label = ""
        lines.append(f"{label:>{label_w}}│{''.join(row)}")
    axis = f"{'':>{label_w}}└home" + "─" * max(0, width - 4 - len(f" {x_max:.0f} m"))
    lines.append(f"{axis} {x_max:.0f} m"[: label_w + 1 + width + 4])
    return lines


# --------------------------------------------------------------------------- Live view


def render(ctx: Context, state: MonitorState) -> RenderableType:
    """The Live dashboard: a fixed-height panel that fits 80×24."""
    snap = state.snapshot
    grid = Table.grid(padding=(0, 1))
    grid.add_column(style="bold", width=9)
    grid.add_column(width=30)
    grid.add_column(style="bold", width=9)
    grid.add_column(width=24)

    phase_style = "bold green" if state.phase is Phase.LANDED else "bold cyan"
    grid.add_row(
        "Mode",
        Text(snap.flight_mode.value, style="bold"),
        "Phase",
        Text(state.phase.value, style=phase_style),
    )
    grid.add_row(
        "Altitude",
        f"{_num(state.altitude_m, '.1f', ' m')}  target {_num(state.target_alt_m, '.1f', ' m')}",
        "Home",
        f"{_num(state.distance_m, '.0f', ' m')}  ETA {_duration(state.eta_home_s)}",
    )
    grid.add_row(
        "Speed",
        f"{_num(state.ground_speed_m_s, '.1f', ' m/s')} ground  "
        f"{_num(state.climb_m_s, '+.1f', ' m/s')} vert",
        "Progress",
        f"{_bar(state.progress, 12)} {state.progress * 100:.0f} %",
    )
    link_style = "bold red" if state.link_lost else ""
    grid.add_row(
        "Battery",
        battery_text(snap),
        "GPS",
        gps_text(snap),
    )
    grid.add_row(
        "Link",
        Text(link_text(state), style=link_style),
        "Elapsed",
        f"{_duration(state.elapsed_s)} in {state.phase.value} {_duration(state.phase_elapsed_s)}",
    )

    chain = Text(phase_chain(ctx.plan, state.phase), overflow="ellipsis", no_wrap=True)
    plan_line = Text(f"Plan  {plan_text(ctx)}", overflow="ellipsis", no_wrap=True)
    chart = Text("\n".join(profile_chart(ctx.plan, state.profile)), style="", no_wrap=True)

    if state.link_lost:
        alert = Text(f"⚠ {link_text(state)} — waiting for heartbeats", style="bold red")
    elif state.warnings:
        alert = Text("⚠ " + " · ".join(t for _, t in state.warnings), style="bold yellow")
    else:
        alert = Text("✓ conforms to the plan", style="green")
    alert.overflow = "ellipsis"
    alert.no_wrap = True

    texts = [f"{_duration(t):>6}  {msg}" for t, msg in state.texts[-TEXT_ROWS:]]
    texts += [""] * (TEXT_ROWS - len(texts))
    messages = Text("\n".join(texts), style="dim", no_wrap=True, overflow="ellipsis")

    title = f"rtlctl {'watch' if ctx.attached else 'return'} · {ctx.vehicle}"
    if ctx.fallback:
        subtitle = Text(FALLBACK_BANNER, style="bold white on red")
    else:
        subtitle = Text("native PX4 Return", style="dim")
    body = Group(grid, chain, plan_line, chart, alert, messages)
    return Panel(
        body,
        title=title,
        title_align="left",
        subtitle=subtitle,
        subtitle_align="right",
        width=WIDTH,
        height=22,
        border_style="red" if ctx.fallback or state.link_lost else "blue",
    )


def _bar(fraction: float, width: int) -> str:
    filled = round(max(0.0, min(1.0, fraction)) * width)
    return "█" * filled + "░" * (width - filled)


# --------------------------------------------------------------------------- lines and JSON


def state_record(state: MonitorState) -> dict[str, Any]:
    """One status as JSON-ready data (the `--json` line schema)."""
    snap = state.snapshot
    return {
        "t_s": round(state.elapsed_s, 2),
        "phase": state.phase.value,
        "mode": snap.flight_mode.value,
        "alt_m": _round(state.altitude_m, 2),
        "target_alt_m": _round(state.target_alt_m, 2),
        "distance_m": _round(state.distance_m, 1),
        "ground_speed_m_s": _round(state.ground_speed_m_s, 2),
        "climb_m_s": _round(state.climb_m_s, 2),
        "eta_home_s": _round(state.eta_home_s, 1),
        "progress": round(state.progress, 3),
        "battery_percent": _round(snap.battery_percent, 1),
        "gps_fix_type": snap.gps_fix_type,
        "satellites": snap.satellites,
        "heartbeat_age_s": _round(state.link_age_s, 2),
        "link_loss_percent": _round(snap.link_loss_percent, 1),
        "link_lost": state.link_lost,
        "warnings": [text for _, text in state.warnings],
        "fallback": state.fallback,
    }


def _round(value: float | None, digits: int) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(value, digits) + 0.0  # + 0.0: no -0.0 in the output


def status_line(state: MonitorState, *, phase: str | None = None) -> str:
    """One human line for non-terminal output; `phase` replaces the phase column."""
    snap = state.snapshot
    parts = [
        f"[{state.elapsed_s:7.1f} s]",
        f"{phase or state.phase.value:<10}",
        f"mode {snap.flight_mode.value}",
        f"alt {_num(state.altitude_m)}/{_num(state.target_alt_m)} m",
        f"home {_num(state.distance_m, '.0f')} m",
        f"gs {_num(state.ground_speed_m_s)} m/s",
        f"vs {_num(state.climb_m_s, '+.1f')} m/s",
        f"eta {_duration(state.eta_home_s)}",
        f"bat {_num(snap.battery_percent, '.0f')} %",
        f"gps {snap.gps_fix_type}D/{snap.satellites}",
        f"link {link_text(state)}",
    ]
    if state.fallback:
        parts.insert(1, "FALLBACK")
    return "  ".join(parts)


def plan_record(ctx: Context) -> dict[str, Any]:
    plan = ctx.plan
    return {
        "event": "start",
        "vehicle": ctx.vehicle,
        "fallback": ctx.fallback,
        "fallback_reason": ctx.fallback_reason or None,
        "attached": ctx.attached,
        "rule": plan.rule.value,
        "rule_source": ctx.rule_source,
        "planned_return_alt_m": round(plan.return_alt_m, 3),
        "return_alt_case": plan.return_altitude.case.name.lower(),
        "explanation": plan.return_altitude.explanation,
        "hold_alt_m": round(plan.hold_alt_m, 3),
        "distance_m": round(plan.distance_m, 1),
        "start_alt_m": round(plan.start_alt_m, 2),
        "phases": [p.value for p in plan.phases],
        "ending": plan.ending.value,
        "time_estimate_s": round(plan.time_estimate_s, 1),
    }


def plan_lines(ctx: Context) -> list[str]:
    plan = ctx.plan
    if ctx.fallback:
        head = f"{FALLBACK_BANNER}: {ctx.vehicle} ({ctx.fallback_reason or 'fallback'})"
    else:
        head = f"{'watching' if ctx.attached else 'Return engaged'}: {ctx.vehicle}"
    return [
        head,
        f"plan: return at {plan_text(ctx)} [{ctx.rule_source}]",
        f"phases: {' › '.join(p.value for p in plan.phases)}; {plan.distance_m:.0f} m from home, "
        f"about {_duration(plan.time_estimate_s)}",
    ]


class LineEmitter:
    """Decides which lines a non-terminal run prints: phase changes, every 5 s, messages,
    warnings as they appear, link loss and recovery. Pure: call `lines(state)` per update."""

    def __init__(self, *, as_json: bool, every_s: float = STATUS_EVERY_S) -> None:
        self.as_json = as_json
        self.every_s = every_s
        self._last_status_s: float | None = None
        self._texts_seen = 0
        self._warnings: set[Warn] = set()
        self._phase: Phase | None = None
        self._link_lost = False

    def lines(self, state: MonitorState) -> list[str]:
        out: list[dict[str, Any]] = []
        unseen = min(state.texts_total - self._texts_seen, len(state.texts))
        self._texts_seen = state.texts_total
        for t, text in state.texts[len(state.texts) - unseen :] if unseen > 0 else ():
            out.append({"event": "message", "t_s": round(t, 2), "text": text})
        if state.link_lost != self._link_lost:
            self._link_lost = state.link_lost
            out.append(
                {
                    "event": "link_lost" if state.link_lost else "link_back",
                    "t_s": round(state.elapsed_s, 2),
                    "heartbeat_age_s": _round(state.link_age_s, 1),
                }
            )
        active = {kind for kind, _ in state.warnings}
        for kind, text in state.warnings:
            if kind not in self._warnings:
                out.append(
                    {
                        "event": "warning",
                        "t_s": round(state.elapsed_s, 2),
                        "kind": kind.value,
                        "text": text,
                    }
                )
        self._warnings = active
        due = self._last_status_s is None or state.elapsed_s - self._last_status_s >= self.every_s
        if state.phase is not self._phase:
            previous = self._phase
            self._phase = state.phase
            rec = {"event": "phase", "previous_phase": previous.value if previous else None}
            out.append({**rec, **state_record(state)})
            self._last_status_s = state.elapsed_s
        elif due:
            out.append({"event": "status", **state_record(state)})
            self._last_status_s = state.elapsed_s
        return [self._format(item, state) for item in out]

    def _format(self, item: dict[str, Any], state: MonitorState) -> str:
        if self.as_json:
            return _json(item)
        event = item["event"]
        t = f"[{item.get('t_s', state.elapsed_s):7.1f} s]"
        if event == "message":
            return f"{t} message: {item['text']}"
        if event == "warning":
            return f"{t} WARNING: {item['text']}"
        if event == "link_lost":
            return f"{t} LINK LOST (no heartbeat for {_num(item['heartbeat_age_s'], '.0f')} s)"
        if event == "link_back":
            return f"{t} link back"
        if event == "phase":
            prev = item["previous_phase"]
            arrow = f"{prev} → {state.phase.value}" if prev else state.phase.value
            return status_line(state, phase=f"phase {arrow}")
        return status_line(state)


def _json(record: dict[str, Any]) -> str:
    return json.dumps(record, ensure_ascii=False, allow_nan=False)


# --------------------------------------------------------------------------- summary


def summary_record(summary: Summary) -> dict[str, Any]:
    cruise_err = (
        None
        if summary.cruise_alt_m is None
        else round(summary.cruise_alt_m - summary.planned_return_alt_m, 2)
    )
    return {
        "event": "summary",
        "duration_s": round(summary.duration_s, 1),
        "peak_alt_m": _round(summary.peak_alt_m, 2),
        "cruise_alt_m": _round(summary.cruise_alt_m, 2),
        "planned_return_alt_m": round(summary.planned_return_alt_m, 2),
        "cruise_error_m": cruise_err,
        "landing_distance_m": _round(summary.landing_distance_m, 2),
        "path_length_m": round(summary.path_length_m, 1),
        "final_phase": summary.final_phase.value,
        "exit_code": int(summary.outcome.code),
        "result": summary.outcome.reason,
        "warnings": list(summary.warnings_seen),
        "fallback": summary.fallback,
    }


def summary_lines(summary: Summary) -> list[str]:
    cruise = "—"
    if summary.cruise_alt_m is not None:
        diff = summary.cruise_alt_m - summary.planned_return_alt_m
        plan = summary.planned_return_alt_m
        cruise = f"{summary.cruise_alt_m:.1f} m (plan {plan:.1f} m, {diff:+.1f} m)"
    lines = [
        f"result: {summary.outcome.reason} (exit {int(summary.outcome.code)})",
        f"duration {_duration(summary.duration_s)}  ·  peak altitude "
        f"{_num(summary.peak_alt_m, '.1f', ' m')}  ·  path {summary.path_length_m:.0f} m",
        f"cruise altitude {cruise}",
        f"landing distance from home {_num(summary.landing_distance_m, '.1f', ' m')}"
        f"  ·  final phase {summary.final_phase.value}",
    ]
    if summary.warnings_seen:
        lines.append("warnings: " + "; ".join(summary.warnings_seen))
    return lines


def summary_renderable(summary: Summary) -> RenderableType:
    ok = int(summary.outcome.code) == 0
    return Panel(
        Text("\n".join(summary_lines(summary))),
        title="summary",
        title_align="left",
        width=WIDTH,
        border_style="green" if ok else "red",
    )
