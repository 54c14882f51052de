"""The words and numbers every view shares: one formatting of a value, a duration, a fix.

Pure string functions of plain data; "—" for anything unknown or not finite.
"""

from __future__ import annotations

import math

from rtlctl.base.snapshot import Snapshot
from rtlctl.base.snapshot import gps_text as gps_text
from rtlctl.core.monitor import MonitorState


def num(value: float | None, fmt: str = ".1f", unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "—"
    text = f"{value:{fmt}}"
    if text.lstrip("+-").strip("0.") == "":  # -0.0 and +0.0 read as 0.0
        text = f"{0.0:{fmt.lstrip('+')}}"
    return f"{text}{unit}"


def duration(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "—"
    s = max(0, round(seconds))
    return f"{s // 60}:{s % 60:02d}" if s >= 60 else f"{s} s"


def link_text(state: MonitorState) -> str:
    if state.link_lost:
        return f"LINK LOST {num(state.link_age_s, '.0f', ' s')}"
    loss = state.snapshot.link_loss_percent
    return f"HB {num(state.link_age_s, '.1f', ' s')} · loss {num(loss, '.0f', ' %')}"


def battery_text(snap: Snapshot) -> str:
    if snap.battery_percent is None and snap.battery_voltage_v is None:
        return "—"
    return f"{num(snap.battery_percent, '.0f', ' %')} {num(snap.battery_voltage_v, '.1f', ' V')}"


def rounded(value: float | None, digits: int) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(value, digits) + 0.0  # + 0.0: no -0.0 in the output
