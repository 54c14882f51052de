"""The fleet table: one row per vehicle — id, phase, altitude against target, distance and time
to its destination, battery, link, and how it ended — 80 columns, readable at 20 rows.

Pure, like the rest of the dashboard: rows of plain data in, lines of styled spans out
(rtlctl.ui.screen draws them). One table for the whole fleet, drawn at a low rate by one screen,
so twenty vehicles cost one frame, not twenty.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rtlctl.core.monitor import MonitorState, Summary
from rtlctl.core.returnlogic import Phase
from rtlctl.ui.dashboard.context import WIDTH
from rtlctl.ui.dashboard.fmt import duration, num
from rtlctl.ui.screen import BoxedFrames, Line, Span, fit

# sysid, phase, alt/target, distance, ETA, battery, link, status (= 76 with the gaps)
_COLS = (4, 9, 13, 7, 6, 5, 9, 16)
_HEADER = ("id", "phase", "alt/target m", "dist", "ETA", "bat", "link", "status")
_INNER_W = WIDTH - 4


@dataclass(frozen=True)
class FleetRow:
    """What the table knows about one vehicle."""

    sysid: int
    state: MonitorState | None = None  # the latest sample, None before the first
    summary: Summary | None = None  # how its workflow ended
    note: str = ""  # what the supervisor says about it ("skipped: on the ground", "refused …")


def _row(cells: Sequence[Span]) -> Line:
    out: list[Span] = []
    for i, ((text, style), width) in enumerate(zip(cells, _COLS, strict=True)):
        out.append((fit(text, width) + (" " if i < len(_COLS) - 1 else ""), style))
    used = sum(_COLS) + len(_COLS) - 1
    out.append((" " * (_INNER_W - used), ""))
    return tuple(out)


def _status(row: FleetRow) -> Span:
    if row.summary is not None:
        code = int(row.summary.outcome.code)
        return (f"exit {code} {row.summary.outcome.reason}", "green" if code == 0 else "bold red")
    if row.note:
        return (row.note, "yellow")
    state = row.state
    if state is None:
        return ("waiting for telemetry", "dim")
    if state.warnings:
        return ("⚠ " + state.warnings[0][1], "bold yellow")
    return (state.snapshot.flight_mode.value + (" · FALLBACK" if state.fallback else ""), "")


def fleet_line(row: FleetRow) -> Line:
    state = row.state
    if state is None:
        return _row(
            [(str(row.sysid), "bold"), ("—", ""), ("—", ""), ("—", ""), ("—", ""), ("—", ""),
             ("—", ""), _status(row)]
        )
    snap = state.snapshot
    phase_style = "bold green" if state.phase is Phase.LANDED else "bold cyan"
    if state.link_lost:
        link: Span = (f"LOST {num(state.link_age_s, '.0f', 's')}", "bold red")
    else:
        link = (f"HB {num(state.link_age_s, '.1f', 's')}", "")
    return _row(
        [
            (str(row.sysid), "bold"),
            (state.phase.value, phase_style),
            (f"{num(state.altitude_m, '.1f')}/{num(state.target_alt_m, '.1f')}", ""),
            (num(state.distance_m, ".0f", " m"), ""),
            (duration(state.eta_home_s), ""),
            (num(snap.battery_percent, ".0f", "%"), ""),
            link,
            _status(row),
        ]
    )


class FleetTable:
    """The whole table as framed lines; unchanged rows come back as the same objects."""

    def __init__(self, title: str) -> None:
        self._frames = BoxedFrames(width=WIDTH, title=title, subtitle=("rtlctl fleet", "dim"))
        self._header = _row([(h, "bold") for h in _HEADER])

    def lines(self, rows: Sequence[FleetRow], footer: str = "") -> list[Line]:
        content = [self._header, *(fleet_line(r) for r in rows)]
        content.append(((fit(footer, _INNER_W), "dim"),))
        border = "red" if any(r.state is not None and r.state.link_lost for r in rows) else "blue"
        return self._frames.lines(content, border)

    @property
    def changed(self) -> bool:
        return self._frames.changed
