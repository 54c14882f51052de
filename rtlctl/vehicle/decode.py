"""Pure decoders from MAVLink numbers to rtlctl's domain names (no MAVSDK import, unit-tested).

The flight mode is decoded from HEARTBEAT.custom_mode rather than MAVSDK's FlightMode because
MAVSDK folds several PX4 modes together and only updates on a heartbeat anyway.
"""

from __future__ import annotations

from typing import Literal

from rtlctl.base.mavmodes import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
from rtlctl.base.snapshot import FlightMode

VehicleType = Literal["mc", "fw", "vtol", "other"]
AutopilotName = Literal["PX4", "ArduPilot", "other"]


_MC_TYPES = {2, 3, 4, 13, 14, 15, 29, 35}  # quad, coax, heli, hexa, octo, tri, dodeca, deca
_FW_TYPES = {1, 16}  # fixed wing, flapping wing
_VTOL_TYPES = set(range(19, 26))  # MAV_TYPE_VTOL_* (19..25)

_PX4_MAIN = {
    1: FlightMode.MANUAL,
    2: FlightMode.ALTCTL,
    3: FlightMode.POSCTL,
    6: FlightMode.OFFBOARD,
}
_PX4_AUTO_SUB = {
    2: FlightMode.TAKEOFF,
    3: FlightMode.HOLD,
    4: FlightMode.MISSION,
    5: FlightMode.RETURN,
    6: FlightMode.LAND,
}

# MAVSDK telemetry.FlightMode numbers, used only when no PX4 HEARTBEAT was decoded.
_MAVSDK_MODE = {
    0: FlightMode.UNKNOWN,
    2: FlightMode.TAKEOFF,
    3: FlightMode.HOLD,
    4: FlightMode.MISSION,
    5: FlightMode.RETURN,
    6: FlightMode.LAND,
    7: FlightMode.OFFBOARD,
    9: FlightMode.MANUAL,
    10: FlightMode.ALTCTL,
    11: FlightMode.POSCTL,
}

# PX4 custom_mode main/sub numbers of the modes rtlctl can request with DO_SET_MODE.
PX4_MODE_NUMBERS: dict[FlightMode, tuple[int, int]] = {
    FlightMode.MANUAL: (1, 0),
    FlightMode.ALTCTL: (2, 0),
    FlightMode.POSCTL: (3, 0),
    FlightMode.HOLD: (4, 3),
    FlightMode.RETURN: (4, 5),
    FlightMode.LAND: (4, 6),
}


def px4_flight_mode(custom_mode: int) -> FlightMode:
    """PX4's custom_mode = main << 16 | sub << 24 (px4-reference.md §4)."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    if main == 4:
        return _PX4_AUTO_SUB.get(sub, FlightMode.OTHER)
    if main == 0:
        return FlightMode.UNKNOWN
    return _PX4_MAIN.get(main, FlightMode.OTHER)


def mavsdk_flight_mode(value: int) -> FlightMode:
    return _MAVSDK_MODE.get(int(value), FlightMode.OTHER)


def vehicle_type_from_mav_type(mav_type: int | None) -> VehicleType | None:
    """None when the HEARTBEAT type says nothing useful (so the caller can fall back)."""
    if mav_type is None:
        return None
    if mav_type in _MC_TYPES:
        return "mc"
    if mav_type in _FW_TYPES:
        return "fw"
    if mav_type in _VTOL_TYPES:
        return "vtol"
    return "other"


def autopilot_name(mav_autopilot: int) -> AutopilotName:
    if mav_autopilot == MAV_AUTOPILOT_PX4:
        return "PX4"
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ArduPilot"
    return "other"


# MAVSDK's FlightSoftwareVersionType → MAVLink FIRMWARE_VERSION_TYPE (the version's last byte)
_TYPE_BYTE = {0: 0, 1: 0, 2: 64, 3: 128, 4: 192, 5: 255}


def flight_sw_version_from_parts(major: int, minor: int, patch: int, version_type: int) -> int:
    """Rebuild AUTOPILOT_VERSION.flight_sw_version (0xMMmmppTT) from MAVSDK's decoded fields."""
    type_byte = _TYPE_BYTE.get(int(version_type), 0)
    return (major & 0xFF) << 24 | (minor & 0xFF) << 16 | (patch & 0xFF) << 8 | type_byte


def release_string(flight_sw_version: int) -> str:
    """0x011000FF → "1.16.0"; pre-releases get a suffix ("1.16.0-rc")."""
    major = (flight_sw_version >> 24) & 0xFF
    minor = (flight_sw_version >> 16) & 0xFF
    patch = (flight_sw_version >> 8) & 0xFF
    type_byte = flight_sw_version & 0xFF
    base = f"{major}.{minor}.{patch}"
    if type_byte >= 255:
        return base
    if type_byte >= 192:
        return base + "-rc"
    if type_byte >= 128:
        return base + "-beta"
    if type_byte >= 64:
        return base + "-alpha"
    return base + "-dev"
