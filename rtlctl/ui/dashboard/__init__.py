"""What the crew sees while a return flies: the Live panel, the profile chart, plain/JSON lines
and the summary, one module each.

Data and rendering are separate (as in rich/textual): the monitor produces a `MonitorState` of
plain numbers; these modules only turn one into text. Nothing here reads a clock, a terminal or
a vehicle, so every view is tested by rendering it into a recording Console.

`context` (what stays fixed: the plan and its source), `fmt` (shared number/text formatting),
`panel` (the Live view), `chart` (the profile), `lines` (pipe and `--json` output), `summary`.
"""

from __future__ import annotations

from rtlctl.ui.dashboard.chart import CHART_ROWS, profile_chart
from rtlctl.ui.dashboard.context import (
    FALLBACK_BANNER,
    WIDTH,
    Context,
    destination_word,
    phase_chain,
    plan_text,
    target_label,
)
from rtlctl.ui.dashboard.fmt import battery_text, gps_text, link_text
from rtlctl.ui.dashboard.lines import (
    STATUS_EVERY_S,
    LineEmitter,
    json_line,
    plan_lines,
    plan_record,
    state_record,
    status_line,
)
from rtlctl.ui.dashboard.panel import PANEL_HEIGHT, TEXT_ROWS, LiveView, render
from rtlctl.ui.dashboard.summary import summary_lines, summary_record, summary_renderable

__all__ = [
    "CHART_ROWS",
    "FALLBACK_BANNER",
    "PANEL_HEIGHT",
    "STATUS_EVERY_S",
    "TEXT_ROWS",
    "WIDTH",
    "Context",
    "LineEmitter",
    "LiveView",
    "battery_text",
    "destination_word",
    "gps_text",
    "json_line",
    "link_text",
    "phase_chain",
    "plan_lines",
    "plan_record",
    "plan_text",
    "profile_chart",
    "render",
    "state_record",
    "status_line",
    "summary_lines",
    "summary_record",
    "summary_renderable",
    "target_label",
]
