"""The Live dashboard panel: a fixed height (22 lines, 80 columns) so that rich redraws it in
place on an 80×24 terminal without flicker or scrolling.

Fixed-width cells cut a long value with an ellipsis rather than wrap it: a wrap would change the
panel's height and make the view jump.
"""

from __future__ import annotations

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.text import Text

from rtlctl.dashboard.chart import profile_chart
from rtlctl.dashboard.context import (
    FALLBACK_BANNER,
    WIDTH,
    Context,
    phase_chain,
    plan_text,
    target_label,
)
from rtlctl.dashboard.fmt import battery_text, duration, gps_text, link_text, num
from rtlctl.monitor import MonitorState
from rtlctl.returnlogic import Phase

TEXT_ROWS = 4
PANEL_HEIGHT = 22

_LABEL_W, _VALUE_W, _LABEL2_W, _VALUE2_W = 9, 30, 9, 24


def _cell(text: str, width: int) -> str:
    """Exactly `width` columns: a long value is cut with an ellipsis, never wrapped (a wrap would
    change the panel's height and make the Live view jump)."""
    if len(text) > width:
        return text[: width - 1] + "…"
    return text.ljust(width)


def _row_text(label: str, value: str | Text, label2: str, value2: str | Text) -> Text:
    """One line of the fixed grid: `label value label2 value2` in fixed columns."""
    row = Text(no_wrap=True, overflow="ellipsis")
    row.append(_cell(label, _LABEL_W), style="bold")
    row.append(" ")
    _append_cell(row, value, _VALUE_W)
    row.append(" ")
    row.append(_cell(label2, _LABEL2_W), style="bold")
    row.append(" ")
    _append_cell(row, value2, _VALUE2_W)
    return row


def _append_cell(row: Text, value: str | Text, width: int) -> None:
    if isinstance(value, Text):
        row.append(_cell(value.plain, width), style=value.style)
    else:
        row.append(_cell(value, width))


class LiveView:
    """The Live dashboard for one watch: the parts fixed by the plan are built once, and a frame
    is rebuilt only when something visible changed (`frame` returns None otherwise), so the
    renderer does no work for a vehicle that shows the same numbers."""

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx
        self._title = f"rtlctl {'watch' if ctx.attached else 'return'} · {ctx.vehicle}"
        if ctx.fallback:
            self._subtitle = Text(FALLBACK_BANNER, style="bold white on red")
        else:
            self._subtitle = Text("native PX4 Return", style="dim")
        self._plan_line = Text(f"Plan  {plan_text(ctx)}", overflow="ellipsis", no_wrap=True)
        self._chain: dict[Phase, Text] = {}
        self._chart_key: tuple[object, ...] | None = None
        self._chart = Text()
        self._key: tuple[object, ...] | None = None

    def frame(self, state: MonitorState) -> RenderableType | None:
        """The panel for `state`, or None when it would look exactly like the last one."""
        lines = self._lines(state)
        key = (tuple(line.plain for line in lines), state.link_lost, state.phase)
        if key == self._key:
            return None
        self._key = key
        return self._panel(lines, state)

    def render(self, state: MonitorState) -> RenderableType:
        return self._panel(self._lines(state), state)

    def _lines(self, state: MonitorState) -> list[Text]:
        snap = state.snapshot
        phase_style = "bold green" if state.phase is Phase.LANDED else "bold cyan"
        link_style = "bold red" if state.link_lost else ""
        rows = [
            _row_text(
                "Mode",
                Text(snap.flight_mode.value, style="bold"),
                "Phase",
                Text(state.phase.value, style=phase_style),
            ),
            _row_text(
                "Altitude",
                f"{num(state.altitude_m, '.1f', ' m')}  target "
                f"{num(state.target_alt_m, '.1f', ' m')}",
                target_label(self.ctx.plan),
                f"{num(state.distance_m, '.0f', ' m')}  ETA {duration(state.eta_home_s)}",
            ),
            _row_text(
                "Speed",
                f"{num(state.ground_speed_m_s, '.1f', ' m/s')} ground  "
                f"{num(state.climb_m_s, '+.1f', ' m/s')} vert",
                "Progress",
                f"{_bar(state.progress, 12)} {state.progress * 100:.0f} %",
            ),
            _row_text("Battery", battery_text(snap), "GPS", gps_text(snap)),
            _row_text(
                "Link",
                Text(link_text(state), style=link_style),
                "Elapsed",
                f"{duration(state.elapsed_s)} in {state.phase.value} "
                f"{duration(state.phase_elapsed_s)}",
            ),
        ]
        chain = self._chain.get(state.phase)
        if chain is None:
            chain = Text(phase_chain(self.ctx.plan, state.phase), overflow="ellipsis", no_wrap=True)
            self._chain[state.phase] = chain

        if state.link_lost:
            alert = Text(f"⚠ {link_text(state)} — waiting for heartbeats", style="bold red")
        elif state.warnings:
            alert = Text("⚠ " + " · ".join(t for _, t in state.warnings), style="bold yellow")
        else:
            alert = Text("✓ conforms to the plan", style="green")
        alert.overflow = "ellipsis"
        alert.no_wrap = True

        texts = [f"{duration(t):>6}  {msg}" for t, msg in state.texts[-TEXT_ROWS:]]
        texts += [""] * (TEXT_ROWS - len(texts))
        messages = Text("\n".join(texts), style="dim", no_wrap=True, overflow="ellipsis")
        return [*rows, chain, self._plan_line, self._chart_for(state), alert, messages]

    def _chart_for(self, state: MonitorState) -> Text:
        """The profile chart, redrawn only when the flown track gained a point."""
        profile = state.profile
        key = (len(profile), profile[-1] if profile else None)
        if key != self._chart_key:
            self._chart_key = key
            self._chart = Text("\n".join(profile_chart(self.ctx.plan, profile)), no_wrap=True)
        return self._chart

    def _panel(self, lines: list[Text], state: MonitorState) -> RenderableType:
        return Panel(
            Group(*lines),
            title=self._title,
            title_align="left",
            subtitle=self._subtitle,
            subtitle_align="right",
            width=WIDTH,
            height=PANEL_HEIGHT,
            border_style="red" if self.ctx.fallback or state.link_lost else "blue",
        )


def render(ctx: Context, state: MonitorState) -> RenderableType:
    """The Live dashboard: a fixed-height panel that fits 80×24."""
    return LiveView(ctx).render(state)


def _bar(fraction: float, width: int) -> str:
    filled = round(max(0.0, min(1.0, fraction)) * width)
    return "█" * filled + "░" * (width - filled)
