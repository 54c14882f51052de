"""AVAILABLE_MODES (MAVLink standard modes protocol) as PX4 1.15 and 1.16 answer it.

A ground station that asks with MAV_CMD_REQUEST_MESSAGE(435, param2 = 0) gets one message per
nav state in PX4's `valid_nav_states_mask` (src/lib/modes/ui.hpp, plus the eight external-mode
slots, listed but not selectable until a ROS 2 mode registers). Standard modes carry no name;
the others carry PX4's nav-state name. What differs between the releases is MAVLink's
MAV_STANDARD_MODE numbering (1.15 still had RETURN_HOME = 5, MISSION = 7, LAND = 8,
TAKEOFF = 9; 1.16 has SAFE_RECOVERY = 5, MISSION = 6, LAND = 7, TAKEOFF = 8 and maps Position,
Altitude and Orbit per vehicle type). Return is 5 in both. Releases before 1.15 have no
AVAILABLE_MODES stream and deny the request, as PX4 denies any message it cannot send.

`--no-rtl` emulates an autopilot without Return: AUTO.RTL is simply not listed.

pymavlink's `common` dialect has no message 435, so it is encoded with the `development`
dialect's class (same framing; its own CRC_EXTRA, 134).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import development

from rtlctl.sim.config import SimConfig

MSG_ID_AVAILABLE_MODES: int = development.MAVLINK_MSG_ID_AVAILABLE_MODES
PROPERTY_ADVANCED = 1
PROPERTY_NOT_USER_SELECTABLE = 2

# PX4 main / AUTO sub modes (px4_custom_mode.h)
_MANUAL, _ALTCTL, _POSCTL, _AUTO, _ACRO, _OFFBOARD, _STAB, _TERMINATION = 1, 2, 3, 4, 5, 6, 7, 10


def _custom(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class _NavState:
    nav_state: int
    name: str
    custom_mode: int
    advanced: bool = True
    selectable: bool = True


# valid_nav_states_mask of PX4 1.15/1.16, in nav_state order (as PX4 enumerates them).
_NAV_STATES: tuple[_NavState, ...] = (
    _NavState(0, "Manual", _custom(_MANUAL)),
    _NavState(1, "Altitude", _custom(_ALTCTL), advanced=False),
    _NavState(2, "Position", _custom(_POSCTL), advanced=False),
    _NavState(3, "Mission", _custom(_AUTO, 4)),
    _NavState(4, "Hold", _custom(_AUTO, 3)),
    _NavState(5, "Return", _custom(_AUTO, 5)),
    _NavState(6, "Position Slow", _custom(_POSCTL, 2)),
    _NavState(10, "Acro", _custom(_ACRO)),
    _NavState(13, "Termination", _custom(_TERMINATION), selectable=False),
    _NavState(14, "Offboard", _custom(_OFFBOARD)),
    _NavState(15, "Stabilized", _custom(_STAB)),
    _NavState(17, "Takeoff", _custom(_AUTO, 2)),
    _NavState(18, "Land", _custom(_AUTO, 6)),
    _NavState(19, "Follow Target", _custom(_AUTO, 8)),
    _NavState(20, "Precision Landing", _custom(_AUTO, 9)),
    _NavState(21, "Orbit", _custom(_POSCTL, 1)),
    _NavState(22, "VTOL Takeoff", _custom(_AUTO, 10)),
    *(
        _NavState(23 + i, "(Mode not available)", _custom(_AUTO, 11 + i), advanced=False,
                  selectable=False)
        for i in range(8)
    ),
)
RETURN_NAV_STATE = 5

# nav_state → MAV_STANDARD_MODE
_STANDARD_1_15 = {5: 5, 3: 7, 18: 8, 17: 9}  # RETURN_HOME, MISSION, LAND, TAKEOFF


def _standard_1_16(nav_state: int, vehicle: str) -> int:
    fixed = {5: 5, 3: 6, 18: 7, 17: 8}  # SAFE_RECOVERY, MISSION, LAND, TAKEOFF
    if nav_state in fixed:
        return fixed[nav_state]
    if nav_state == 1:
        return 4  # ALTITUDE_HOLD
    if nav_state == 2 and vehicle != "vtol":
        return 1 if vehicle == "mc" else 3  # POSITION_HOLD / CRUISE
    if nav_state == 21:
        return 2  # ORBIT
    return 0


def supports_available_modes(cfg: SimConfig) -> bool:
    return cfg.release[:2] >= (1, 15)


def available_modes(cfg: SimConfig, mode_index: int = 0) -> list[Any] | None:
    """The AVAILABLE_MODES answer to a request (0 = all, else the 1-based index); None when
    PX4 would deny it (release without the stream, or an index beyond number_modes)."""
    if not supports_available_modes(cfg):
        return None
    states = [s for s in _NAV_STATES if not (cfg.no_rtl and s.nav_state == RETURN_NAV_STATE)]
    total = len(states)
    if mode_index < 0 or mode_index > total:
        return None
    old = cfg.release[:2] < (1, 16)
    out: list[Any] = []
    for index, s in enumerate(states, start=1):
        if mode_index not in (0, index):
            continue
        if old:
            std = _STANDARD_1_15.get(s.nav_state, 0)
        else:
            std = _standard_1_16(s.nav_state, cfg.vehicle)
        props = (PROPERTY_ADVANCED if s.advanced else 0) | (
            0 if s.selectable else PROPERTY_NOT_USER_SELECTABLE
        )
        name = b"" if std else s.name.encode()
        out.append(
            development.MAVLink_available_modes_message(
                total, index, std, s.custom_mode, props, name
            )
        )
    return out
