"""What the crew sees while a return flies: rich renderables, plain lines, JSON lines, a summary.

Data and rendering are separate (as in rich/textual): the monitor produces a `MonitorState` of
plain numbers; this module only turns one into text. Nothing here reads a clock, a terminal or a
vehicle, so every view is tested by rendering it into a recording Console.

The Live view has a fixed height (22 lines, 80 columns) so that rich redraws it in place without
flicker or scrolling on an 80×24 terminal.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any

from rich.console import RenderableType
from rich.panel import Panel
from rich.text import Text

from rtlctl.monitor import MonitorState, Summary, Warn
from rtlctl.planning import profile_points
from rtlctl.returnlogic import Phase, Plan
from rtlctl.screen import BoxedFrames, Line, Span, fit, to_text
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
    x_max = max(plan.distance_m, max((d for d, _ in flown), default=0.0), 1.0) * 1.05
    y_max = max(_plan_top(plan), max((a for _, a in flown), default=0.0)) * 1.1
    grid = [list(row) for row in _planned_grid(plan, width, rows, x_max, y_max)]
    sx = (width - 1) / x_max
    sy = (rows - 1) / y_max
    for d, a in flown:
        grid[_row(a, sy, rows)][_col(d, sx, width)] = "•"
    if flown:
        d, a = flown[-1]
        grid[_row(a, sy, rows)][_col(d, sx, width)] = "◆"
    return _frame(grid, x_max, y_max, width)


class ProfileChart:
    """`profile_chart` kept up to date point by point: the flown track only ever grows (or is
    thinned, which redraws it), so each frame draws the points that are new since the last one
    instead of the whole track — the same rows, for a fraction of the work."""

    def __init__(self, plan: Plan, width: int = WIDTH - 12, rows: int = CHART_ROWS) -> None:
        self.plan, self.width, self.rows = plan, width, rows
        self._plan_x = max(plan.distance_m, 1.0)
        self._plan_y = _plan_top(plan)
        self._grid: list[list[str]] = []
        self._scale: tuple[float, float] | None = None
        self._drawn: tuple[tuple[float, float], ...] = ()
        self._d_max = self._a_max = 0.0
        self._now: tuple[int, int] | None = None  # the cell of '◆'
        self._lines: list[str] = []

    def lines(self, flown: tuple[tuple[float, float], ...]) -> list[str]:
        if (flown is self._drawn or flown == self._drawn) and self._lines:
            return self._lines
        n = len(self._drawn)
        grows = n <= len(flown) and (n == 0 or flown[n - 1] == self._drawn[-1])
        new = flown[n:] if grows else flown
        if not grows:
            self._d_max = self._a_max = 0.0
        for d, a in new:
            self._d_max = max(self._d_max, d)
            self._a_max = max(self._a_max, a)
        x_max = max(self._plan_x, self._d_max) * 1.05
        y_max = max(self._plan_y, self._a_max) * 1.1
        if not grows or (x_max, y_max) != self._scale:
            self._scale = (x_max, y_max)
            self._grid = [
                list(row) for row in _planned_grid(self.plan, self.width, self.rows, x_max, y_max)
            ]
            self._now = None
            new = flown
        sx = (self.width - 1) / x_max
        sy = (self.rows - 1) / y_max
        grid, rows, width = self._grid, self.rows, self.width
        if self._now is not None:
            grid[self._now[0]][self._now[1]] = "•"
        for d, a in new:
            grid[_row(a, sy, rows)][_col(d, sx, width)] = "•"
        if flown:
            d, a = flown[-1]
            self._now = (_row(a, sy, rows), _col(d, sx, width))
            grid[self._now[0]][self._now[1]] = "◆"
        self._drawn = flown
        self._lines = _frame(grid, x_max, y_max, width)
        return self._lines


def _col(d: float, sx: float, width: int) -> int:
    return min(width - 1, max(0, round(d * sx)))


def _row(a: float, sy: float, rows: int) -> int:
    return min(rows - 1, max(0, round((rows - 1) - a * sy)))


@functools.lru_cache(maxsize=8)
def _plan_top(plan: Plan) -> float:
    return max([plan.return_alt_m, *(a for _, a in profile_points(plan)), 1.0])


@functools.lru_cache(maxsize=8)
def _planned_grid(plan: Plan, width: int, rows: int, x_max: float, y_max: float) -> tuple[str, ...]:
    """The planned path drawn once per plan and scale: it never changes while watching."""
    grid = [[" "] * width for _ in range(rows)]
    sx, sy = (width - 1) / x_max, (rows - 1) / y_max
    steps = max(2, 2 * width)
    for (d0, a0), (d1, a1) in itertools.pairwise(profile_points(plan)):
        for i in range(steps + 1):
            f = i / steps
            grid[_row(a0 + (a1 - a0) * f, sy, rows)][_col(d0 + (d1 - d0) * f, sx, width)] = "·"
    return tuple("".join(row) for row in grid)


def _frame(grid: list[list[str]], x_max: float, y_max: float, width: int) -> list[str]:
    rows = len(grid)
    label_w = 6
    lines = []
    for i, row in enumerate(grid):
        label = f"{y_max:.0f} m" if i == 0 else "0" if i == rows - 1 else ""
        lines.append(f"{label:>{label_w}}│{''.join(row)}")
    axis = f"{'':>{label_w}}└home" + "─" * max(0, width - 4 - len(f" {x_max:.0f} m"))
    lines.append(f"{axis} {x_max:.0f} m"[: label_w + 1 + width + 4])
    return lines


# --------------------------------------------------------------------------- Live view

_LABEL_W, _VALUE_W, _LABEL2_W, _VALUE2_W = 9, 30, 9, 24
LIVE_HEIGHT = 22  # fixed, so that the frame is redrawn in place on an 80×24 terminal
_INNER_W = WIDTH - 4


def _cell(text: str, width: int) -> str:
    """Exactly `width` columns: a long value is cut with an ellipsis, never wrapped (a wrap would
    change the panel's height and make the Live view jump)."""
    return fit(text, width)


@functools.lru_cache(maxsize=256)
def _row_line(label: str, value: Span, label2: str, value2: Span) -> Line:
    """One line of the fixed grid: `label value label2 value2` in fixed columns (cached: most
    rows read the same from one frame to the next)."""
    return (
        (_cell(label, _LABEL_W) + " ", "bold"),
        (_cell(value[0], _VALUE_W) + " ", value[1]),
        (_cell(label2, _LABEL2_W) + " ", "bold"),
        (_cell(value2[0], _VALUE2_W), value2[1]),
        (" " * (_INNER_W - _LABEL_W - _VALUE_W - _LABEL2_W - _VALUE2_W - 3), ""),
    )


class LiveView:
    """The Live dashboard for one watch, as lines of styled spans (rtlctl.screen draws them).

    The parts fixed by the plan are built once, the chart only when the flown track gained a
    point, and `frame` returns None when the frame would look exactly like the last one, so the
    renderer does no work for a vehicle that shows the same numbers.
    """

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self._title = f"rtlctl {'watch' if ctx.attached else 'return'} · {ctx.vehicle}"
        if ctx.fallback:
            self._subtitle: Span = (FALLBACK_BANNER, "bold white on red")
        else:
            self._subtitle = ("native PX4 Return", "dim")
        self._plan_line: Line = ((fit(f"Plan  {plan_text(ctx)}", _INNER_W), ""),)
        self._chain: dict[Phase, Line] = {}
        self._chart = ProfileChart(ctx.plan)
        self._chart_rows: list[str] = []
        self._chart_lines: list[Line] = []
        self._panel = BoxedFrames(width=WIDTH, title=self._title, subtitle=self._subtitle)
        self._texts_seen: tuple[tuple[float, str], ...] | None = None
        self._messages: list[Line] = []

    def frame(self, state: MonitorState) -> list[Line] | None:
        """The framed lines for `state`, or None when they would look exactly like the last."""
        lines = self._panel.lines(self._lines(state), self._border(state))
        return lines if self._panel.changed else None

    def lines(self, state: MonitorState) -> list[Line]:
        return self._panel.lines(self._lines(state), self._border(state))

    def _lines(self, state: MonitorState) -> list[Line]:
        snap = state.snapshot
        phase_style = "bold green" if state.phase is Phase.LANDED else "bold cyan"
        link_style = "bold red" if state.link_lost else ""
        rows = [
            _row_line(
                "Mode", (snap.flight_mode.value, "bold"), "Phase", (state.phase.value, phase_style)
            ),
            _row_line(
                "Altitude",
                (
                    f"{_num(state.altitude_m, '.1f', ' m')}  target "
                    f"{_num(state.target_alt_m, '.1f', ' m')}",
                    "",
                ),
                "Home",
                (f"{_num(state.distance_m, '.0f', ' m')}  ETA {_duration(state.eta_home_s)}", ""),
            ),
            _row_line(
                "Speed",
                (
                    f"{_num(state.ground_speed_m_s, '.1f', ' m/s')} ground  "
                    f"{_num(state.climb_m_s, '+.1f', ' m/s')} vert",
                    "",
                ),
                "Progress",
                (f"{_bar(state.progress, 12)} {state.progress * 100:.0f} %", ""),
            ),
            _row_line("Battery", (battery_text(snap), ""), "GPS", (gps_text(snap), "")),
            _row_line(
                "Link",
                (link_text(state), link_style),
                "Elapsed",
                (
                    f"{_duration(state.elapsed_s)} in {state.phase.value} "
                    f"{_duration(state.phase_elapsed_s)}",
                    "",
                ),
            ),
        ]
        chain = self._chain.get(state.phase)
        if chain is None:
            chain = ((fit(phase_chain(self.ctx.plan, state.phase), _INNER_W), ""),)
            self._chain[state.phase] = chain

        if state.link_lost:
            alert: Span = (f"⚠ {link_text(state)} — waiting for heartbeats", "bold red")
        elif state.warnings:
            alert = ("⚠ " + " · ".join(t for _, t in state.warnings), "bold yellow")
        else:
            alert = ("✓ conforms to the plan", "green")

        if state.texts is not self._texts_seen:
            texts = [f"{_duration(t):>6}  {msg}" for t, msg in state.texts[-TEXT_ROWS:]]
            texts += [""] * (TEXT_ROWS - len(texts))
            self._messages = [((fit(t, _INNER_W), "dim"),) for t in texts]
            self._texts_seen = state.texts
        messages = self._messages
        return [
            *rows,
            chain,
            self._plan_line,
            *self._chart_for(state),
            ((fit(alert[0], _INNER_W), alert[1]),),
            *messages,
        ]

    def _chart_for(self, state: MonitorState) -> list[Line]:
        """The profile chart, redrawn only when the flown track gained a point."""
        rows = self._chart.lines(state.profile)
        if rows is not self._chart_rows:
            self._chart_rows = rows
            self._chart_lines = [((fit(row, _INNER_W), ""),) for row in rows]
        return self._chart_lines

    def _border(self, state: MonitorState) -> str:
        return "red" if self.ctx.fallback or state.link_lost else "blue"


def render(ctx: Context, state: MonitorState) -> RenderableType:
    """The Live dashboard: a fixed-height panel that fits 80×24."""
    return to_text(LiveView(ctx).lines(state))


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
