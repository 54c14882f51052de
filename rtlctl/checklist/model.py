"""A checklist as validated plain data: what to measure and the thresholds, nothing else.

Every step carries the line it was written on, so a failing step (or a bad value found later)
points the crew back to the exact line of their file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

from rtlctl.base.snapshot import FlightMode
from rtlctl.core.destination import DestinationKind
from rtlctl.core.returnlogic import Rule

if TYPE_CHECKING:
    from rtlctl.base.dem import Dem


class GpsFix(StrEnum):
    """The fix a step asks for, ordered by quality; values are MAVLink GPS_FIX_TYPE minima."""

    FIX_2D = "2d"
    FIX_3D = "3d"
    RTK = "rtk"

    @property
    def min_fix_type(self) -> int:
        return {GpsFix.FIX_2D: 2, GpsFix.FIX_3D: 3, GpsFix.RTK: 5}[self]


@dataclass(frozen=True, kw_only=True)
class Step:
    """Common to every step: where it was written and what to call it in reports."""

    line: int = 0
    label: str = ""  # `name:` in the file; defaults to the step type

    @property
    def type(self) -> str:
        return STEP_TYPE_OF[type(self)]

    @property
    def title(self) -> str:
        return self.label or self.type


@dataclass(frozen=True, kw_only=True)
class GpsStep(Step):
    min_fix: GpsFix | None = None
    min_satellites: int | None = None
    max_hdop: float | None = None


@dataclass(frozen=True, kw_only=True)
class HomeStep(Step):
    set: bool = True
    max_distance_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class BatteryStep(Step):
    min_percent: float | None = None
    min_voltage_v: float | None = None


@dataclass(frozen=True, kw_only=True)
class ParamsStep(Step):
    profile: Path
    apply: bool = False


@dataclass(frozen=True, kw_only=True)
class ReturnAltitudeStep(Step):
    min_m: float | None = None
    max_m: float | None = None
    rule: Rule | None = None  # default: the autopilot's release, as `rtlctl plan`
    # `from: [N, E, UP]`: plan a return started there (metres from home) instead of from where
    # the vehicle is — what a preflight wants to know while the vehicle still sits on home.
    start_offset: tuple[float, float, float] | None = None


@dataclass(frozen=True, kw_only=True)
class DestinationStep(Step):
    """Where Return goes (issue 10 item 8): home, a rally point or the mission landing, from
    where the vehicle is or from `from: [N, E, UP]`; fails on a destination PX4 cannot use."""

    expect: DestinationKind | None = None  # None: only that the destination is usable
    rule: Rule | None = None
    start_offset: tuple[float, float, float] | None = None


@dataclass(frozen=True, kw_only=True)
class TerrainClearanceStep(Step):
    """The planned return against the elevation model `check --terrain FILE` gives: fails when
    it clears the ground by less than `margin_m` (issue 18)."""

    margin_m: float = 15.0  # core.groundwatch.DEFAULT_MARGIN_M
    rule: Rule | None = None
    start_offset: tuple[float, float, float] | None = None
    dem: Dem | None = None  # set by `check --terrain` before the run


@dataclass(frozen=True, kw_only=True)
class ReturnAvailableStep(Step):
    allow_fallback: bool = True  # false: the autopilot's own Return is required


@dataclass(frozen=True, kw_only=True)
class LinkStep(Step):
    max_heartbeat_age_s: float | None = None
    max_loss_percent: float | None = None


@dataclass(frozen=True, kw_only=True)
class ModeStep(Step):
    expected: tuple[FlightMode, ...]


@dataclass(frozen=True, kw_only=True)
class ArmedStep(Step):
    expected: bool


@dataclass(frozen=True, kw_only=True)
class ConfirmStep(Step):
    question: str


# Steps whose condition can be measured from telemetry, so `wait: until:` can poll them.
ConditionStep = (
    GpsStep
    | HomeStep
    | BatteryStep
    | LinkStep
    | ModeStep
    | ArmedStep
    | ReturnAltitudeStep
    | ReturnAvailableStep
)


@dataclass(frozen=True, kw_only=True)
class WaitStep(Step):
    seconds: float | None = None  # a plain pause
    until: ConditionStep | None = None  # or: poll until this holds ...
    timeout_s: float = 60.0  # ... for at most this long
    poll_s: float = 0.5


STEP_TYPES: dict[str, type[Step]] = {
    "gps": GpsStep,
    "home": HomeStep,
    "battery": BatteryStep,
    "params": ParamsStep,
    "return_altitude": ReturnAltitudeStep,
    "return_available": ReturnAvailableStep,
    "destination": DestinationStep,
    "terrain_clearance": TerrainClearanceStep,
    "link": LinkStep,
    "mode": ModeStep,
    "armed": ArmedStep,
    "confirm": ConfirmStep,
    "wait": WaitStep,
}
STEP_TYPE_OF: dict[type[Step], str] = {v: k for k, v in STEP_TYPES.items()}


@dataclass(frozen=True)
class Checklist:
    name: str
    path: Path
    steps: tuple[Step, ...]
    stop_on_fail: bool = False
    description: str = ""
    profiles: tuple[Path, ...] = field(default_factory=tuple)  # every profile a step reads
