"""PX4 flight modes as they travel in HEARTBEAT.custom_mode (px4-reference.md §4)."""

from __future__ import annotations

from enum import Enum


class Mode(Enum):
    """(main_mode, sub_mode) as PX4's px4_custom_mode.h numbers them."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    TAKEOFF = (4, 2)
    HOLD = (4, 3)  # AUTO.LOITER
    MISSION = (4, 4)
    RETURN = (4, 5)  # AUTO.RTL
    LAND = (4, 6)
    OFFBOARD = (6, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def px4_name(self) -> str:
        return _PX4_NAMES[self]

    @property
    def main_mode(self) -> int:
        return int(self.value[0])

    @property
    def is_auto(self) -> bool:
        return self.main_mode == 4

    @property
    def needs_position(self) -> bool:
        return self.is_auto or self in (Mode.POSCTL, Mode.OFFBOARD)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Mode | None:
        if main == 4 and sub == 0:
            return Mode.HOLD  # "AUTO" alone: PX4 picks Hold
        for m in cls:
            if m.value == (main, sub) or (main != 4 and m.value[0] == main):
                return m
        return None


_PX4_NAMES = {
    Mode.MANUAL: "MANUAL",
    Mode.ALTCTL: "ALTCTL",
    Mode.POSCTL: "POSCTL",
    Mode.TAKEOFF: "AUTO.TAKEOFF",
    Mode.HOLD: "AUTO.LOITER",
    Mode.MISSION: "AUTO.MISSION",
    Mode.RETURN: "AUTO.RTL",
    Mode.LAND: "AUTO.LAND",
    Mode.OFFBOARD: "OFFBOARD",
}
