"""The Live dashboard panel: a fixed height (22 lines, 80 columns) so that it is redrawn in
place on an 80×24 terminal without flicker or scrolling.

The view produces lines of styled spans already cut to width (rtlctl.ui.screen draws them with no
layout work per frame); a line that did not change comes back as the same object, so neither
the view nor the screen redoes it. Fixed-width cells cut a long value with an ellipsis rather
than wrap it: a wrap would change the panel's height and make the view jump.
"""

from __future__ import annotations

import functools

from rich.console import RenderableType

from rtlctl.core.monitor import MonitorState
from rtlctl.core.returnlogic import Phase
from rtlctl.ui.dashboard.chart import ProfileChart
from rtlctl.ui.dashboard.context import (
    FALLBACK_BANNER,
    WIDTH,
    Context,
    phase_chain,
    plan_text,
    target_label,
)
from rtlctl.ui.dashboard.fmt import battery_text, duration, gps_text, link_text, num
from rtlctl.ui.screen import BoxedFrames, Line, Span, fit, to_text

TEXT_ROWS = 4
PANEL_HEIGHT = 22

_LABEL_W, _VALUE_W, _LABEL2_W, _VALUE2_W = 9, 30, 9, 24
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
    """The Live dashboard for one watch, as lines of styled spans (rtlctl.ui.screen draws them).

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
        self._chart = ProfileChart(ctx.plan, ground=ctx.ground)
        self._chart_rows: list[str] = []
        self._chart_lines: list[Line] = []
        self._panel = BoxedFrames(width=WIDTH, title=self._title, subtitle=self._subtitle)
        self._texts_seen: tuple[tuple[float, str], ...] | None = None
        self._messages: list[Line] = []

    def frame(self, state: MonitorState) -> list[Line] | None:
        """The framed lines for `state`, or None when they would look exactly like the last."""
        lines = self.lines(state)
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
                    f"{num(state.altitude_m, '.1f', ' m')}  target "
                    f"{num(state.target_alt_m, '.1f', ' m')}",
                    "",
                ),
                target_label(self.ctx.plan),
                (f"{num(state.distance_m, '.0f', ' m')}  ETA {duration(state.eta_home_s)}", ""),
            ),
            _row_line(
                "Speed",
                (
                    f"{num(state.ground_speed_m_s, '.1f', ' m/s')} ground  "
                    f"{num(state.climb_m_s, '+.1f', ' m/s')} vert",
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
                    f"{duration(state.elapsed_s)} in {state.phase.value} "
                    f"{duration(state.phase_elapsed_s)}",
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
            texts = [f"{duration(t):>6}  {msg}" for t, msg in state.texts[-TEXT_ROWS:]]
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
