"""ArduPilot (ardupilot-reference.md): identity and mode numbers; ArduCopter only.

Supported commands grow here as each is done right on ArduCopter; anything not listed is refused
with exit 9 before a byte is sent. ArduPlane and the other vehicles are not supported at all.
"""

from __future__ import annotations

from collections.abc import Mapping

from rtlctl.base.mavmodes import (
    COPTER_MODES,
    COPTER_RTL,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
)
from rtlctl.base.paramcodec import float32_text
from rtlctl.core.arducopter_rtl import ArduCopterParams
from rtlctl.core.autopilots.ardupilot_params import ARDUPILOT_CATALOGUE
from rtlctl.core.autopilots.base import Autopilot, Command, IntEncoding, NativeParam
from rtlctl.core.catalogue import Release
from rtlctl.core.returnlogic import Rule, release_from_version
from rtlctl.core.settings import Value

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

# What an ArduCopter plan reads: RTL, waypoint and landing speeds, and the altitude fence.
PLAN_PARAM_NAMES: tuple[str, ...] = (
    *ArduCopterParams.NAMES_4_6, *ArduCopterParams.NAMES_4_7,
    "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ALT_MAX", "FENCE_MARGIN",
    "RALLY_LIMIT_KM", "RALLY_INCL_HOME",
)


def copter_rule(flight_sw_version: int) -> Rule | None:
    """ArduCopter 4.x's RTL altitude rule has been the same since 4.0 (mode_rtl.cpp);
    rtlctl checked it on 4.6.3."""
    release = release_from_version(flight_sw_version)
    return Rule.ARDUCOPTER_4_6 if release is not None and release[0] == 4 else None


def copter_warnings(
    final: Mapping[str, Value], _vehicle_type: str | None = None, _release: Release | None = None
) -> list[str]:
    """Combinations ArduCopter stores without a word but that rarely mean what the crew wants."""
    out: list[str] = []
    for name, scale in (("RTL_ALT_FINAL", 100.0), ("RTL_ALT_FINAL_M", 1.0)):
        v = final.get(name)
        if v is not None and float(v) > 0:
            out.append(f"{name} {float32_text(float(v))}: the vehicle ends the return "
                       f"hovering {float(v) / scale:g} m over home and never lands by itself")
    slope = final.get("RTL_CONE_SLOPE")
    if slope is not None and 0 < float(slope) < 0.5:
        out.append(f"RTL_CONE_SLOPE {float32_text(float(slope))} is below 0.5, which "
                   "ArduCopter treats as no cone at all")
    return out


ARDUPILOT = Autopilot(
    family="ArduPilot",
    mav_autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    encoding=IntEncoding.C_CAST,
    supported={"mc": frozenset({Command.STATUS, Command.SET_PARAMS, Command.GET_PARAMS,
                                Command.DIFF, Command.PLAN, Command.RETURN, Command.WATCH,
                                Command.FALLBACK, Command.CHECK, Command.RALLY_SET,
                                Command.RALLY_GET, Command.RALLY_CLEAR})},
    firmware_names={"mc": "ArduCopter", "fw": "ArduPlane", "vtol": "ArduPlane",
                    "other": "ArduPilot"},
    return_mode_name="RTL",
    catalogue=ARDUPILOT_CATALOGUE,
    neutral=ARDUPILOT_NEUTRAL,
    rule_for=copter_rule,
    plan_param_names=PLAN_PARAM_NAMES,
    return_custom_mode=COPTER_RTL,
    mode_names=COPTER_MODES,
    return_param_names=("RTL_ALT", "RTL_ALT_M"),
    setpoints_basis="ArduCopter flies setpoints in GUIDED",
    rally_whole_m_above_home=True,
    profile_warnings=copter_warnings,
)

