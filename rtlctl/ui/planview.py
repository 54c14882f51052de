"""`rtlctl plan` as text: the return altitude and why, the phases, the time, the fallback."""

from __future__ import annotations

import math
import textwrap

from rtlctl.core.destination import ReturnPath
from rtlctl.core.planning import PlanReport, RuleChoice
from rtlctl.core.returnlogic import Airframe, Ending, Plan

_AIRFRAME = {Airframe.MC: "multicopter", Airframe.FW: "fixed-wing", Airframe.VTOL: "VTOL"}


def duration_text(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "until you end it"
    s = round(seconds)
    return f"{s // 60} min {s % 60:02d} s" if s >= 60 else f"{s} s"


def _where(plan: Plan) -> str:
    dest = plan.destination
    return "home" if dest is None else dest.label


def ending_text(plan: Plan) -> str:
    dest = plan.destination
    if dest is not None and dest.hovers:
        return f"hovers where Return started, at {plan.start_alt_m:.1f} m, until you end it"
    if dest is not None and dest.follows_mission:
        end = "home" if dest.is_home else "the mission's landing"
        return f"lands at {end} (the path follows the mission)"
    if dest is not None and dest.path is ReturnPath.MISSION_LANDING:
        return "flies the mission's landing sequence and lands"
    where = _where(plan)
    if plan.ending is Ending.LAND:
        return f"lands at {where}"
    if plan.ending is Ending.CIRCLE:
        return (
            f"circles {where} at {plan.hold_alt_m:.1f} m, radius {plan.params.loiter_radius_m:g} "
            "m, until you end it (RTL_LAND_DELAY -1)"
        )
    why = "RTL_LAND_DELAY -1" if plan.rule.is_px4 else (
        "RTL_ALT_FINAL above 0" if plan.params.land_delay_s >= 0 else "RTL_LOIT_TIME negative")
    return f"hovers over {where} at {plan.hold_alt_m:.1f} m until you end it ({why})"


def destination_lines(plan: Plan) -> list[str]:
    """"Destination: rally point 2 — …, 62 m away, closer than home at 151 m" and its hazard."""
    dest = plan.destination
    if dest is None:
        return []
    where = f"N {dest.north_m:.1f} m, E {dest.east_m:.1f} m from home"
    if abs(dest.up_m) >= 0.05:
        where += f", {dest.up_m:.1f} m above it"
    text = dest.reason if dest.is_home else f"{dest.reason} ({where})"
    lines = wrap("Destination:", text)
    if dest.follows_mission:
        items = ", ".join(str(i) for i in dest.mission_items)
        lines += wrap(
            "Path:",
            f"follows the mission through items {items}"
            + (" then home" if dest.is_home else "")
            + "; rtlctl predicts the waypoints and where it ends, not the altitudes or the time "
            "along them (the phase table below is only the altitude rule's view)",
        )
    elif dest.path is ReturnPath.MISSION_LANDING:
        items = ", ".join(str(i) for i in dest.landing_items)
        lines += wrap("Path:", f"straight to the landing, then the mission's items {items}")
    if dest.hazard is not None:
        lines += wrap("WARNING:", dest.hazard)
    return lines


def _rule_text(plan: Plan, choice: RuleChoice) -> str:
    return f"{plan.rule.value} — {plan.rule.label}; {choice.source}"


def wrap(label: str, text: str, width: int = 80) -> list[str]:
    """`label` padded to 17 columns, `text` wrapped under it (the view fits 80 columns)."""
    return textwrap.wrap(
        text, width, initial_indent=f"{label:<17}", subsequent_indent=" " * 17
    ) or [label]


def phase_table(plan: Plan) -> list[str]:
    lines = [f"  {'phase':<11}{'over':<7}{'target alt':>11}{'horizontal':>12}  time"]
    there = "home" if plan.returns_home else "dest"
    for s in plan.steps:
        over = there if s.over_home else "start"
        lines.append(
            f"  {s.phase.value:<11}{over:<7}{s.target_alt_m:>9.1f} m{s.horizontal_m:>10.1f} m"
            f"  {duration_text(s.duration_s)}"
        )
    return lines


def render(report: PlanReport, *, fallback: bool = False) -> list[str]:
    """The whole plan view; `fallback` shows the fallback's plan in full instead of one line."""
    plan = report.fallback_plan if fallback else report.plan
    choice = report.fallback_rule_choice if fallback else report.rule_choice
    facts = report.facts
    who = (
        "offline"
        if facts is None
        else facts.label if facts.release_text else f"{facts.label} (release unknown)"
    )
    mode = (
        " in fixed-wing flight" if plan.fixed_wing_return and plan.airframe is Airframe.VTOL else ""
    )
    title = "Offboard fallback plan" if fallback else "Return plan"
    start = report.start
    where = f"{start.distance_m:.1f} m from home, {start.altitude_m:.1f} m above home"
    if start.north_m is not None and start.east_m is not None:
        where += f" (N {start.north_m:.1f} m, E {start.east_m:.1f} m)"
    head = f"{plan.return_alt_m:.1f} m above home — {plan.return_altitude.case.value}"
    dest = plan.destination
    if dest is not None and not dest.is_home and plan.rule.is_px4:  # ArduCopter: above home
        above_home = plan.return_alt_m + plan.destination_up_m
        head = (
            f"{plan.return_alt_m:.1f} m above {dest.label} ({above_home:.1f} m above home) — "
            f"{plan.return_altitude.case.value}"
        )
    if dest is not None and dest.hovers:
        head = "none: PX4 cannot use its destination (see WARNING)"
    lines = [
        f"{title}: {who}, {_AIRFRAME[plan.airframe]}{mode}",
        *wrap("From:", where),
        *destination_lines(plan),
        *wrap("Return altitude:", head),
        *wrap("Rule:", _rule_text(plan, choice)),
        *wrap("Phases:", f"{' → '.join(p.value for p in plan.phases)}; {ending_text(plan)}"),
        "",
        *phase_table(plan),
        "",
    ]
    holds = any(not math.isfinite(s.duration_s) for s in plan.steps)
    cruise = report.speeds.fw_cruise_m_s if plan.fixed_wing_return else report.speeds.cruise_m_s
    src = _speed_source(report, plan)
    lines += wrap(
        "Time estimate:",
        f"{duration_text(plan.time_estimate_s)}"
        + (" to home and the hold" if holds else "")
        + f" (cruise {cruise:g} m/s{src})",
    )
    lines += wrap("Parameters:", _params_text(report, plan))
    if fallback:
        other = (
            "its own Return flies the same plan"
            if report.fallback_same
            else f"its own Return would return at {report.plan.return_alt_m:.1f} m "
            f"(rule {report.plan.rule.value})"
        )
        lines += wrap("Autopilot:", other)
    else:
        lines += wrap("Fallback:", fallback_line(report))
    for note in report.notes:
        lines += wrap("Note:", note)
    return lines


def fallback_line(report: PlanReport) -> str:
    fb = report.fallback_plan
    if report.fallback_same:
        return (
            f"if the autopilot lacks Return, rtlctl's offboard fallback flies the same plan "
            f"(rule {fb.rule.value}: {report.fallback_rule_choice.source})"
        )
    return (
        f"if the autopilot lacks Return, rtlctl's offboard fallback returns at "
        f"{fb.return_alt_m:.1f} m ({fb.return_altitude.case.value}; rule {fb.rule.value}: "
        f"{report.fallback_rule_choice.source}); see `rtlctl plan --fallback`"
    )


def _speed_source(report: PlanReport, plan: Plan) -> str:
    name = "FW_AIRSPD_TRIM" if plan.fixed_wing_return else "MPC_XY_CRUISE"
    source = report.params.source.get(name)
    return (
        f" from {name}"
        if source == "vehicle"
        else (f" from the profile's {name}" if source == "profile" else ", default")
    )


def _params_text(report: PlanReport, plan: Plan) -> str:
    p = plan.params
    if not plan.rule.is_px4:
        return _ardupilot_params_text(report)
    values = [
        ("RTL_RETURN_ALT", f"{p.return_alt_m:g}"),
        ("RTL_DESCEND_ALT", f"{p.descend_alt_m:g}"),
        ("RTL_LAND_DELAY", f"{p.land_delay_s:g}"),
        ("RTL_MIN_DIST", f"{p.min_dist_m:g}"),
        ("RTL_CONE_ANG", f"{p.cone_angle_deg}"),
        ("NAV_ACC_RAD", f"{p.acc_rad_m:g}"),
    ]
    text = ", ".join(f"{n} {v}" for n, v in values)
    sources = {report.params.source.get(n, "default") for n, _ in values}
    if sources == {"vehicle"}:
        return text + " (from the vehicle)"
    if sources == {"profile"}:
        return text + " (from the profile)"
    if sources == {"default"}:
        return text + f" ({plan.rule.value} defaults)"
    detail = ", ".join(f"{n}: {report.params.source.get(n, 'default')}" for n, _ in values)
    return text + f" (sources — {detail})"


def _ardupilot_params_text(report: PlanReport) -> str:
    """The vehicle's own names and units, and whether each came from the vehicle."""
    shown = [n for n in ("RTL_ALT", "RTL_ALT_M", "RTL_CLIMB_MIN", "RTL_CLIMB_MIN_M",
                         "RTL_CONE_SLOPE", "RTL_ALT_FINAL", "RTL_ALT_FINAL_M", "RTL_LOIT_TIME",
                         "RTL_SPEED", "RTL_SPEED_MS", "WPNAV_SPEED")
             if n in report.params.values]
    text = ", ".join(f"{n} {report.params.values[n]:g}" for n in shown) or "none read"
    sources = {report.params.source.get(n, "default") for n in shown}
    if sources == {"vehicle"}:
        return text + " (from the vehicle)"
    return text + " (others: ArduCopter defaults)"
