"""PX4: the family rtlctl was built for. Every command on every airframe type it flies."""

from __future__ import annotations

from rtlctl.base.mavmodes import MAV_AUTOPILOT_PX4
from rtlctl.core.autopilots.base import ALL_COMMANDS, Autopilot, IntEncoding, NativeParam
from rtlctl.core.catalogue import PX4_CATALOGUE
from rtlctl.core.returnlogic import rule_for_version

PX4_NEUTRAL: dict[str, tuple[NativeParam, ...]] = {
    "return_alt_m": (NativeParam("RTL_RETURN_ALT", 1, "m"),),
    "descend_alt_m": (NativeParam("RTL_DESCEND_ALT", 1, "m"),),
    "land_delay_s": (NativeParam("RTL_LAND_DELAY", 1, "s"),),
}

PX4 = Autopilot(
    family="PX4",
    mav_autopilot=MAV_AUTOPILOT_PX4,
    encoding=IntEncoding.BYTEWISE,
    supported={"mc": ALL_COMMANDS, "fw": ALL_COMMANDS, "vtol": ALL_COMMANDS,
               "other": ALL_COMMANDS},
    catalogue=PX4_CATALOGUE,
    neutral=PX4_NEUTRAL,
    rule_for=rule_for_version,
    return_param_names=("RTL_RETURN_ALT",),
    setpoints_basis="PX4 accepts Offboard setpoints",
    destination_param="RTL_TYPE",
)
