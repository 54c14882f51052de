"""Rally points and mission items as plain data, shared by the return logic, the files and the sim.

Kept apart from `returnlogic` because three readers need the same shapes with no behaviour: the
pure destination choice, the file formats (rtlctl YAML, QGroundControl `.plan`) and the mission
protocol on both sides of the link (the adapter and `rtlctl sim`). Values are stored exactly as
they travel in MISSION_ITEM_INT (frame included), so a point in a frame PX4's Return cannot read
(px4-reference.md §9: frame 6 makes Return hover or fly away) stays visible as what it is.

No I/O: every value is an argument.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum


class MissionType(IntEnum):
    """MAV_MISSION_TYPE: which list a mission-protocol transfer is about."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


class Frame(IntEnum):
    """The MAV_FRAME values a rally point or mission item can carry."""

    GLOBAL = 0  # altitude AMSL
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3  # altitude above home
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


# The only frames PX4's Return reads a rally point in (rtl.cpp handles 0 and 3; §9).
RETURN_SAFE_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT})
AMSL_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_INT})
RELATIVE_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})


class MavCmd(IntEnum):
    """The MAV_CMD numbers the destination choice and the files care about."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_LOITER_TO_ALT = 31
    NAV_VTOL_TAKEOFF = 84
    NAV_VTOL_LAND = 85
    DO_LAND_START = 189
    NAV_RALLY_POINT = 5100


LAND_COMMANDS = frozenset({MavCmd.NAV_LAND, MavCmd.NAV_VTOL_LAND})


@dataclass(frozen=True)
class RallyPoint:
    """One rally point as stored on the vehicle.

    `alt_m` is in the point's own frame: AMSL for frames 0/5, above home for 3/6. Use
    `alt_amsl_m(home_alt_amsl_m)` rather than reading `alt_m` directly.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    frame: int = Frame.GLOBAL_RELATIVE_ALT

    @property
    def return_safe(self) -> bool:
        """Whether PX4's Return understands this point's frame (frames 0 and 3 only)."""
        return self.frame in RETURN_SAFE_FRAMES

    def alt_amsl_m(self, home_alt_amsl_m: float) -> float:
        if self.frame in RELATIVE_FRAMES:
            return home_alt_amsl_m + self.alt_m
        return self.alt_m


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT of a mission (type 0), with lat/lon already in degrees."""

    seq: int
    command: int
    frame: int = Frame.GLOBAL_RELATIVE_ALT
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    autocontinue: bool = True

    def alt_amsl_m(self, home_alt_amsl_m: float) -> float:
        if self.frame in RELATIVE_FRAMES:
            return home_alt_amsl_m + self.alt_m
        return self.alt_m


@dataclass(frozen=True)
class Mission:
    """A mission (type 0) as stored on the vehicle, in sequence order."""

    items: tuple[MissionItem, ...] = field(default_factory=tuple)

    def land_start_index(self) -> int | None:
        """Index of the first DO_LAND_START, where PX4's mission landing begins."""
        for i, item in enumerate(self.items):
            if item.command == MavCmd.DO_LAND_START:
                return i
        return None

    def land_index(self) -> int | None:
        """Index of the first land item after DO_LAND_START (the landing's end)."""
        start = self.land_start_index()
        if start is None:
            return None
        for i in range(start, len(self.items)):
            if self.items[i].command in LAND_COMMANDS:
                return i
        return None

    @property
    def has_landing(self) -> bool:
        return self.land_index() is not None
