"""ArduCopter's flight modes as HEARTBEAT.custom_mode numbers them (ArduCopter/mode.h)."""

from __future__ import annotations

from enum import IntEnum

from rtlctl.sim.modes import Mode


class CopterMode(IntEnum):
    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    POSHOLD = 16
    BRAKE = 17

    @property
    def requires_position(self) -> bool:
        """Mode::requires_GPS(): refused with "requires position" without a position fix."""
        return self in _NEEDS_POSITION

    @property
    def allows_arming(self) -> bool:
        """Mode::allows_arming() for a ground station: never in RTL, LAND, BRAKE or AUTO."""
        return self not in (CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE, CopterMode.AUTO)

    @property
    def has_user_takeoff(self) -> bool:
        """Modes in which MAV_CMD_NAV_TAKEOFF works (Mode::has_user_takeoff)."""
        return self in (CopterMode.GUIDED, CopterMode.LOITER, CopterMode.POSHOLD,
                        CopterMode.ALT_HOLD)

    @property
    def is_guided(self) -> bool:
        return self is CopterMode.GUIDED

    @property
    def is_auto(self) -> bool:
        """Autopilot-flown modes (HEARTBEAT's AUTO flag)."""
        return self in (CopterMode.AUTO, CopterMode.GUIDED, CopterMode.RTL, CopterMode.LAND)

    @property
    def behaves_like(self) -> Mode:
        """The shared sim's mode with the same flight behaviour (hold, land, return, …)."""
        return _BEHAVIOUR[self]


_NEEDS_POSITION = frozenset({CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL,
                             CopterMode.AUTO, CopterMode.POSHOLD, CopterMode.BRAKE})

_BEHAVIOUR = {
    CopterMode.STABILIZE: Mode.MANUAL,
    CopterMode.ALT_HOLD: Mode.ALTCTL,
    CopterMode.AUTO: Mode.MISSION,
    CopterMode.GUIDED: Mode.OFFBOARD,
    CopterMode.LOITER: Mode.POSCTL,
    CopterMode.RTL: Mode.RETURN,
    CopterMode.LAND: Mode.LAND,
    CopterMode.POSHOLD: Mode.POSCTL,
    CopterMode.BRAKE: Mode.HOLD,
}


def copter_mode(number: int) -> CopterMode | None:
    try:
        return CopterMode(number)
    except ValueError:
        return None
