"""The terrain part of `rtlctl plan`: clearance, the ridge, the altitude that clears, the chart."""

from __future__ import annotations

from rtlctl.core.planning import PlanReport
from rtlctl.core.terrain import TerrainReport, suggested_setting, terrain_notes
from rtlctl.ui.dashboard.chart import profile_chart
from rtlctl.ui.planview import wrap


def clearance_text(t: TerrainReport) -> str:
    verdict = "clears" if t.min_clearance_m >= t.margin_m else "DOES NOT CLEAR"
    what = "above the ground (follows terrain)" if t.follows_terrain else "over the ground"
    return (
        f"{t.min_clearance_m:.1f} m {what} at its lowest, {t.at_distance_m:.0f} m from the "
        f"destination — {t.ridge_text}; {verdict} the {t.margin_m:g} m margin"
    )


def suggestion_text(t: TerrainReport, setting: str) -> str:
    if t.follows_terrain:
        return f"the altitude is kept above the ground: {setting} or more clears it"
    return (
        f"{t.suggested_return_alt_m:.0f} m above the destination clears terrain + "
        f"{t.margin_m:g} m (the plan flies {t.return_alt_m:.1f} m; set {setting})"
    )


def circle_text(t: TerrainReport) -> str:
    assert t.loiter_clearance_m is not None
    verdict = "clears" if t.loiter_clears else "DOES NOT CLEAR"
    return (
        f"the circle over the destination (at the descent altitude) is {t.loiter_clearance_m:.1f}"
        f" m over the ground at its lowest; {verdict} the margin (RTL_DESCEND_ALT "
        f"{t.suggested_descend_alt_m:.0f} clears it)"
    )


def terrain_lines(t: TerrainReport, report: PlanReport) -> list[str]:
    """The lines `plan --terrain` adds under the plan, the chart with the ground last."""
    lines = [
        "",
        *wrap("Terrain:", clearance_text(t)),
        *wrap("Clears with:", suggestion_text(t, suggested_setting(report, t))),
        *(wrap("Circle:", circle_text(t)) if t.loiter_clearance_m is not None else []),
        *wrap("Sampled:", f"{t.samples} points, every {t.spacing_m:.2f} m (the DEM's pixel)"),
    ]
    for note in terrain_notes(t):
        lines += wrap("WARNING:" if "home" in note else "Note:", note)
    ground = () if t.follows_terrain else t.profile
    return [*lines, "", *profile_chart(report.plan, (), width=66, rows=9, ground=ground)]
