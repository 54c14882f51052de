"""Output for a pipe or a script: plain lines or JSON lines, one per event worth a line.

Phase changes, a status every 5 s, each autopilot message, each new warning, link lost and
back; `LineEmitter` decides which, from consecutive monitor states, without reading a clock.
"""

from __future__ import annotations

import json
from typing import Any

from rtlctl.core.monitor import MonitorState, Warn
from rtlctl.core.returnlogic import Phase, Plan
from rtlctl.ui.dashboard.context import (
    FALLBACK_BANNER,
    Context,
    destination_word,
    plan_text,
    target_label,
)
from rtlctl.ui.dashboard.fmt import duration, link_text, num, rounded

STATUS_EVERY_S = 5.0


def state_record(state: MonitorState) -> dict[str, Any]:
    """One status as JSON-ready data (the `--json` line schema)."""
    snap = state.snapshot
    return {
        "t_s": round(state.elapsed_s, 2),
        "phase": state.phase.value,
        "mode": snap.flight_mode.value,
        "alt_m": rounded(state.altitude_m, 2),
        "target_alt_m": rounded(state.target_alt_m, 2),
        "distance_m": rounded(state.distance_m, 1),
        "ground_speed_m_s": rounded(state.ground_speed_m_s, 2),
        "climb_m_s": rounded(state.climb_m_s, 2),
        "eta_home_s": rounded(state.eta_home_s, 1),
        "progress": round(state.progress, 3),
        "battery_percent": rounded(snap.battery_percent, 1),
        "gps_fix_type": snap.gps_fix_type,
        "satellites": snap.satellites,
        "heartbeat_age_s": rounded(state.link_age_s, 2),
        "link_loss_percent": rounded(snap.link_loss_percent, 1),
        "link_lost": state.link_lost,
        "warnings": [text for _, text in state.warnings],
        "fallback": state.fallback,
    }


def status_line(
    state: MonitorState, *, phase: str | None = None, plan: Plan | None = None
) -> str:
    """One human line for non-terminal output; `phase` replaces the phase column; `plan` names
    the destination when it is not home ("→ rally 2 62 m")."""
    snap = state.snapshot
    where = "home" if plan is None else target_label(plan).lower()
    parts = [
        f"[{state.elapsed_s:7.1f} s]",
        f"{phase or state.phase.value:<10}",
        f"mode {snap.flight_mode.value}",
        f"alt {num(state.altitude_m)}/{num(state.target_alt_m)} m",
        f"{where} {num(state.distance_m, '.0f')} m",
        f"gs {num(state.ground_speed_m_s)} m/s",
        f"vs {num(state.climb_m_s, '+.1f')} m/s",
        f"eta {duration(state.eta_home_s)}",
        f"bat {num(snap.battery_percent, '.0f')} %",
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
        "destination": _destination_record(plan),
    }


def _destination_record(plan: Plan) -> dict[str, Any] | None:
    dest = plan.destination
    if dest is None:
        return None
    return {
        "kind": dest.kind.value,
        "index": dest.index,
        "label": dest.label,
        "north_m": round(dest.north_m, 2),
        "east_m": round(dest.east_m, 2),
        "up_m": round(dest.up_m, 2),
        "distance_m": round(dest.distance_m, 1),
        "reason": dest.reason,
        "path": dest.path.value,
        "hazard": dest.hazard,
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
        f"phases: {' › '.join(p.value for p in plan.phases)}; {plan.distance_m:.0f} m from "
        f"{destination_word(plan)}, "
        f"about {duration(plan.time_estimate_s)}",
    ]


class LineEmitter:
    """Decides which lines a non-terminal run prints: phase changes, every 5 s, messages,
    warnings as they appear, link loss and recovery. Pure: call `lines(state)` per update."""

    def __init__(self, *, as_json: bool, every_s: float = STATUS_EVERY_S) -> None:
        self.as_json = as_json
        self.every_s = every_s
        self.plan: Plan | None = None  # set at start: names the destination in status lines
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
                    "heartbeat_age_s": rounded(state.link_age_s, 1),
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
            return json_line(item)
        event = item["event"]
        t = f"[{item.get('t_s', state.elapsed_s):7.1f} s]"
        if event == "message":
            return f"{t} message: {item['text']}"
        if event == "warning":
            return f"{t} WARNING: {item['text']}"
        if event == "link_lost":
            return f"{t} LINK LOST (no heartbeat for {num(item['heartbeat_age_s'], '.0f')} s)"
        if event == "link_back":
            return f"{t} link back"
        if event == "phase":
            prev = item["previous_phase"]
            arrow = f"{prev} → {state.phase.value}" if prev else state.phase.value
            return status_line(state, phase=f"phase {arrow}", plan=self.plan)
        return status_line(state, plan=self.plan)


def json_line(record: dict[str, Any]) -> str:
    return json.dumps(record, ensure_ascii=False, allow_nan=False)
