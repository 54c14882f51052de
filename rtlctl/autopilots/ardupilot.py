"""ArduPilot (ardupilot-reference.md): identity and mode numbers; ArduCopter only.

Supported commands grow here as each is done right on ArduCopter; anything not listed is refused
with exit 9 before a byte is sent. ArduPlane and the other vehicles are not supported at all.
"""

from __future__ import annotations

from rtlctl.arducopter_rtl import ArduCopterParams
from rtlctl.autopilots.ardupilot_params import ARDUPILOT_CATALOGUE
from rtlctl.autopilots.base import Autopilot, Command, IntEncoding, NativeParam
from rtlctl.returnlogic import Rule, release_from_version
from rtlctl.snapshot import FlightMode

MAV_AUTOPILOT_ARDUPILOTMEGA = 3

# ArduCopter custom_mode numbers (ArduCopter/mode.h)
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE",
    16: "POSHOLD", 17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS",
    21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID",
    26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE",
}
COPTER_GUIDED = 4
COPTER_LOITER = 5
COPTER_RTL = 6
COPTER_LAND = 9
COPTER_BRAKE = 17

# 4.7's metre names first: the vehicle's release decides which one it has.
ARDUPILOT_NEUTRAL: dict[str, tuple[NativeParam, ...]] = {
    "return_alt_m": (NativeParam("RTL_ALT_M", 1, "m"), NativeParam("RTL_ALT", 100, "cm")),
    "final_alt_m": (NativeParam("RTL_ALT_FINAL_M", 1, "m"),
                    NativeParam("RTL_ALT_FINAL", 100, "cm")),
    "land_delay_s": (NativeParam("RTL_LOIT_TIME", 1000, "ms"),),
    "climb_min_m": (NativeParam("RTL_CLIMB_MIN_M", 1, "m"),
                    NativeParam("RTL_CLIMB_MIN", 100, "cm")),
    "cone_slope": (NativeParam("RTL_CONE_SLOPE", 1, ""),),
    "speed_m_s": (NativeParam("RTL_SPEED_MS", 1, "m/s"), NativeParam("RTL_SPEED", 100, "cm/s")),
}

# Copter mode → rtlctl's mode: RTL is Return, LOITER holds, GUIDED takes setpoints (the
# fallback's Offboard), BRAKE is only "other" (arming is refused there until GUIDED).
_FLIGHT_MODES: dict[int, FlightMode] = {
    0: FlightMode.MANUAL, 2: FlightMode.ALTCTL, 3: FlightMode.MISSION, 4: FlightMode.OFFBOARD,
    5: FlightMode.HOLD, 6: FlightMode.RETURN, 9: FlightMode.LAND, 16: FlightMode.POSCTL,
}


def copter_flight_mode(custom_mode: int) -> FlightMode:
    return _FLIGHT_MODES.get(int(custom_mode), FlightMode.OTHER)


# ArduPilot sends nothing but HEARTBEAT until asked (its SRn_ rates on a fresh link, and MAVSDK
# 4 leaves its rates at 0): what rtlctl reads, at the rates PX4 streams them.
STREAM_RATES_HZ: dict[int, float] = {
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

# What an ArduCopter plan reads: RTL, waypoint and landing speeds, and the altitude fence.
PLAN_PARAM_NAMES: tuple[str, ...] = (
    *ArduCopterParams.NAMES_4_6, *ArduCopterParams.NAMES_4_7,
    "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ALT_MAX", "FENCE_MARGIN",
)


def copter_rule(flight_sw_version: int) -> Rule | None:
    """ArduCopter 4.x's RTL altitude rule has been the same since 4.0 (mode_rtl.cpp);
    rtlctl checked it on 4.6.3."""
    release = release_from_version(flight_sw_version)
    return Rule.ARDUCOPTER_4_6 if release is not None and release[0] == 4 else None


ARDUPILOT = Autopilot(
    family="ArduPilot",
    mav_autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    encoding=IntEncoding.C_CAST,
    supported={"mc": frozenset({Command.STATUS, Command.SET_PARAMS, Command.GET_PARAMS,
                                Command.DIFF, Command.PLAN, Command.RETURN, Command.WATCH,
                                Command.FALLBACK, Command.CHECK})},
    firmware_names={"mc": "ArduCopter", "fw": "ArduPlane", "vtol": "ArduPlane",
                    "other": "ArduPilot"},
    return_mode_name="RTL",
    catalogue=ARDUPILOT_CATALOGUE,
    neutral=ARDUPILOT_NEUTRAL,
    rule_for=copter_rule,
    plan_param_names=PLAN_PARAM_NAMES,
    flight_mode=copter_flight_mode,
    stream_rates_hz=STREAM_RATES_HZ,
    return_custom_mode=COPTER_RTL,
    mode_names=COPTER_MODES,
    hold_custom_mode=COPTER_LOITER,
    hold_mode_name="LOITER",
    return_param_names=("RTL_ALT", "RTL_ALT_M"),
    setpoints_basis="ArduCopter flies setpoints in GUIDED",
)


def copter_mode_name(custom_mode: int) -> str:
    return COPTER_MODES.get(int(custom_mode), f"mode {int(custom_mode)}")
