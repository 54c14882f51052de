"""The end of a watch: how the return went, as JSON, as lines, and as a panel."""

from __future__ import annotations

from typing import Any

from rich.console import RenderableType
from rich.panel import Panel
from rich.text import Text

from rtlctl.core.monitor import Summary
from rtlctl.ui.dashboard.context import WIDTH
from rtlctl.ui.dashboard.fmt import duration, num, rounded


def summary_record(summary: Summary) -> dict[str, Any]:
    cruise_err = (
        None
        if summary.cruise_alt_m is None
        else round(summary.cruise_alt_m - summary.planned_return_alt_m, 2)
    )
    return {
        "event": "summary",
        "duration_s": round(summary.duration_s, 1),
        "peak_alt_m": rounded(summary.peak_alt_m, 2),
        "cruise_alt_m": rounded(summary.cruise_alt_m, 2),
        "planned_return_alt_m": round(summary.planned_return_alt_m, 2),
        "cruise_error_m": cruise_err,
        "landing_distance_m": rounded(summary.landing_distance_m, 2),
        "destination": summary.destination,
        "landing_home_distance_m": rounded(summary.landing_home_distance_m, 2),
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
        f"duration {duration(summary.duration_s)}  ·  peak altitude "
        f"{num(summary.peak_alt_m, '.1f', ' m')}  ·  path {summary.path_length_m:.0f} m",
        f"cruise altitude {cruise}",
        f"landing distance from {summary.destination} "
        f"{num(summary.landing_distance_m, '.1f', ' m')}"
        + (
            ""
            if summary.landing_home_distance_m is None
            else f", from home {summary.landing_home_distance_m:.1f} m"
        )
        + f"  ·  final phase {summary.final_phase.value}",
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
