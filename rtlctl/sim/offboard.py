"""Offboard setpoints as PX4 receives them: the latest setpoint and the stream's timing.

Timing is in wall time on purpose: the ground station streams in wall time whatever the sim's
speedup, so PX4's entry rule (~1 s of setpoints at > 2 Hz) and its loss timeout (COM_OF_LOSS_T)
must be measured against the same clock or a sped-up sim would drop out of Offboard at once.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import Any

# SET_POSITION_TARGET_* type_mask bits (POSITION_TARGET_TYPEMASK)
_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111 << 3
_IGNORE_YAW = 1 << 10

MIN_RATE_GAP_S = 0.5  # slower than 2 Hz breaks a run of setpoints
ENTRY_STREAM_S = 1.0  # PX4 enters Offboard after about a second of setpoints


class SetpointKind(Enum):
    POSITION = "position"
    VELOCITY = "velocity"


@dataclass(frozen=True)
class Setpoint:
    """A setpoint resolved into the sim's local frame (north, east, up from the origin)."""

    kind: SetpointKind
    n: float = 0.0
    e: float = 0.0
    up: float = 0.0
    vn: float = 0.0
    ve: float = 0.0
    vu: float = 0.0
    yaw_rad: float | None = None


def wants_position(type_mask: int) -> bool:
    return (type_mask & _IGNORE_POS) != _IGNORE_POS


def wants_velocity(type_mask: int) -> bool:
    return (type_mask & _IGNORE_VEL) != _IGNORE_VEL


def yaw_of(msg: Any) -> float | None:
    if msg.type_mask & _IGNORE_YAW:
        return None
    yaw = float(msg.yaw)
    return yaw if math.isfinite(yaw) else None


class OffboardStream:
    """Arrival times of setpoints (wall clock) and the latest one."""

    def __init__(self) -> None:
        self.latest: Setpoint | None = None
        self.last_rx_wall: float | None = None
        self.run_start_wall: float | None = None
        self.count = 0
        self.intervals_ms: deque[float] = deque(maxlen=20_000)

    def record(self, wall: float, setpoint: Setpoint) -> None:
        if self.last_rx_wall is not None:
            gap = wall - self.last_rx_wall
            self.intervals_ms.append(gap * 1000.0)
            if gap > MIN_RATE_GAP_S:
                self.run_start_wall = wall
        else:
            self.run_start_wall = wall
        self.last_rx_wall = wall
        self.latest = setpoint
        self.count += 1

    def age_s(self, wall: float) -> float:
        return math.inf if self.last_rx_wall is None else wall - self.last_rx_wall

    def streaming(self, wall: float) -> bool:
        """Setpoints are arriving at more than 2 Hz right now."""
        return self.age_s(wall) <= MIN_RATE_GAP_S

    def ready(self, wall: float) -> bool:
        """PX4 would switch into Offboard now: a run of >2 Hz setpoints for about a second."""
        return (
            self.streaming(wall)
            and self.run_start_wall is not None
            and wall - self.run_start_wall >= ENTRY_STREAM_S
        )

    def stats(self) -> dict[str, float | int | None]:
        vals = sorted(self.intervals_ms)

        def pct(q: float) -> float | None:
            if not vals:
                return None
            return round(vals[min(len(vals) - 1, int(q * (len(vals) - 1) + 0.5))], 2)

        return {
            "count": self.count,
            "interval_p50_ms": pct(0.5),
            "interval_p99_ms": pct(0.99),
            "interval_max_ms": round(vals[-1], 2) if vals else None,
            "last_rx_wall_s": self.last_rx_wall,
        }
