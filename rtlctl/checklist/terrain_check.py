"""The `terrain_clearance` step: the planned return against `check --terrain FILE`'s DEM."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from rtlctl.base.errors import RtlctlError, UsageError
from rtlctl.checklist.model import Checklist, TerrainClearanceStep
from rtlctl.checklist.result import Outcome, outcome
from rtlctl.core.planning import PlanReport

if TYPE_CHECKING:
    from rtlctl.base.dem import Dem


def with_dem(checklist: Checklist, dem: Dem | None) -> Checklist:
    """The checklist with `check --terrain`'s DEM in its terrain steps; exit 2 (before
    connecting) when a terrain step has none."""
    steps = [s for s in checklist.steps if isinstance(s, TerrainClearanceStep)]
    if steps and dem is None:
        raise UsageError(
            f"{checklist.path}:{steps[0].line}: a terrain_clearance step needs the elevation "
            "model: give --terrain FILE"
        )
    if not steps:
        return checklist
    return replace(checklist, steps=tuple(
        replace(s, dem=dem) if isinstance(s, TerrainClearanceStep) else s
        for s in checklist.steps))


def check_terrain_clearance(
    step: TerrainClearanceStep, report: PlanReport | None, why_not: str = ""
) -> Outcome:
    expected = {"margin_m": step.margin_m}
    exp_txt = f"clears the ground by ≥ {step.margin_m:g} m"
    if report is None or step.dem is None:
        why = why_not or "cannot plan the return"
        return outcome([why], {"min_clearance_m": None}, expected, "—", exp_txt)
    from rtlctl.core.terrain import (
        in_terrain_frame,
        plan_clearance,
        plan_samples,
        query_points,
        shortfall_text,
        suggested_setting,
        terrain_notes,
        terrain_to_dict,
    )

    dem = step.dem
    try:
        v = report.places.vehicle if report.places is not None else None
        if v is not None:
            ground = dem.sampler_for([v.lat_deg], [v.lon_deg]).ground_m(v.lat_deg, v.lon_deg)
            report = in_terrain_frame(report, ground)
        samples = plan_samples(report, dem.resolution_m)
        sampler = dem.sampler_for(*query_points(report, samples))
        t = plan_clearance(report, samples, sampler, step.margin_m, dem.resolution_m)
    except RtlctlError as exc:
        return outcome([exc.message], {"min_clearance_m": None}, expected, "—", exp_txt)
    fails = [] if t.clears else [shortfall_text(t, suggested_setting(report, t))]
    m_txt = (f"{t.min_clearance_m:.1f} m over {t.ridge_text}; "
             f"{t.suggested_return_alt_m:.0f} m clears")
    return outcome(fails, terrain_to_dict(t), expected, m_txt, exp_txt,
                   warnings=terrain_notes(t))
