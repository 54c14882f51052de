"""What stays fixed while watching (the plan and where it came from), and its one-line texts."""

from __future__ import annotations

from dataclasses import dataclass

from rtlctl.core.groundwatch import GroundWatch
from rtlctl.core.returnlogic import Phase, Plan

WIDTH = 80  # the Live view fits an 80×24 terminal
FALLBACK_BANNER = "FALLBACK — rtlctl is flying"


@dataclass(frozen=True)
class Context:
    """What stays fixed while watching: the plan and where it came from."""

    plan: Plan
    vehicle: str  # "quad · PX4 1.16.0"
    rule_source: str  # why this rule ("PX4 1.16.0", "--rule")
    fallback: bool = False
    attached: bool = False  # `rtlctl watch`: plan made mid-flight
    fallback_reason: str = ""  # why rtlctl flies (UNSUPPORTED, never engaged, --fallback force)
    ground: tuple[tuple[float, float], ...] = ()  # --terrain: (to destination, ground above it)
    terrain: GroundWatch | None = None  # --terrain: the in-flight clearance warning


def phase_chain(plan: Plan, current: Phase) -> str:
    """CLIMB › RETURN › [LAND] › LANDED, the current phase bracketed."""
    phases = list(plan.phases)
    if current not in phases:
        phases.append(current)
    return " › ".join(f"[{p.value}]" if p is current else p.value for p in phases)


def target_label(plan: Plan) -> str:
    """Where the return goes, as the dashboard shows it: "Home" or "→ rally 2"."""
    dest = plan.destination
    return "Home" if dest is None or plan.returns_home else f"→ {dest.short_label}"


def destination_word(plan: Plan) -> str:
    """The destination in a sentence: "home", "rally point 2", "the mission landing"."""
    dest = plan.destination
    return "home" if dest is None or plan.returns_home else dest.label


def plan_text(ctx: Context) -> str:
    plan = ctx.plan
    decision = plan.return_altitude
    return f"{plan.return_alt_m:.1f} m — {decision.case.value} ({plan.rule.label})"
