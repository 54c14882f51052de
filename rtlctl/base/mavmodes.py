"""Per autopilot family, what its HEARTBEAT numbers mean and what its link needs: plain data.

Both the adapter (rtlctl/vehicle: decoding the mode, asking for streams, holding without BRAKE)
and rtlctl.core.autopilots (the families as the workflows see them) read this one definition; it
imports nothing but the snapshot's FlightMode, so the adapter stays the bottom layer.
"""

from __future__ import annotations

from rtlctl.base.snapshot import FlightMode

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

# ArduCopter custom_mode numbers (ArduCopter/mode.h)
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE",
    16: "POSHOLD", 17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS",
    21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID",
    26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE",
}
COPTER_LOITER = 5
COPTER_RTL = 6

# Copter mode → rtlctl's mode: RTL is Return, LOITER holds, GUIDED takes setpoints (the
# fallback's Offboard), BRAKE is only "other" (arming is refused there until GUIDED).
_COPTER_FLIGHT_MODES: dict[int, FlightMode] = {
    0: FlightMode.MANUAL, 2: FlightMode.ALTCTL, 3: FlightMode.MISSION, 4: FlightMode.OFFBOARD,
    5: FlightMode.HOLD, 6: FlightMode.RETURN, 9: FlightMode.LAND, 16: FlightMode.POSCTL,
}

# ArduPilot sends nothing but HEARTBEAT until asked (its SRn_ rates on a fresh link, and MAVSDK
# 4 leaves its rates at 0): what rtlctl reads, at the rates PX4 streams them.
ARDUPILOT_STREAM_RATES_HZ: dict[int, float] = {
    33: 10.0,  # GLOBAL_POSITION_INT: position, altitude, velocity, heading
    32: 10.0,  # LOCAL_POSITION_NED: velocity NED
    30: 10.0,  # ATTITUDE
    74: 4.0,  # VFR_HUD
    24: 2.0,  # GPS_RAW_INT: fix, satellites, HDOP
    245: 2.0,  # EXTENDED_SYS_STATE: landed state
    1: 1.0,  # SYS_STATUS: battery
    147: 1.0,  # BATTERY_STATUS
    242: 0.5,  # HOME_POSITION
}


def copter_flight_mode(custom_mode: int) -> FlightMode:
    return _COPTER_FLIGHT_MODES.get(int(custom_mode), FlightMode.OTHER)


def flight_mode_for(mav_autopilot: int, custom_mode: int) -> FlightMode | None:
    """A non-PX4 family's mode; None when rtlctl does not decode that autopilot's numbers."""
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return copter_flight_mode(custom_mode)
    return None


def hold_mode_for(mav_autopilot: int) -> tuple[str, int] | None:
    """(name, custom_mode) to hold position where MAVSDK's hold() is wrong: ArduCopter's LOITER
    (hold() sends BRAKE there, after which arming is refused until GUIDED)."""
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return COPTER_MODES[COPTER_LOITER], COPTER_LOITER
    return None


def stream_rates_for(mav_autopilot: int) -> dict[int, float]:
    """Message id → Hz to ask for after connecting; empty for an autopilot that streams alone."""
    if mav_autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return dict(ARDUPILOT_STREAM_RATES_HZ)
    return {}
