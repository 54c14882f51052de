"""PX4: the family rtlctl was built for. Every command on every airframe type it flies."""

from __future__ import annotations

from collections.abc import Mapping

from rtlctl.base.mavmodes import MAV_AUTOPILOT_PX4
from rtlctl.base.paramcodec import float32_text
from rtlctl.core.autopilots.base import ALL_COMMANDS, Autopilot, IntEncoding, NativeParam
from rtlctl.core.catalogue import PX4_CATALOGUE, Release, release_text
from rtlctl.core.returnlogic import RETURN_PARAM_NAMES, rule_for_version
from rtlctl.core.settings import Value

PX4_NEUTRAL: dict[str, tuple[NativeParam, ...]] = {
    "return_alt_m": (NativeParam("RTL_RETURN_ALT", 1, "m"),),
    "descend_alt_m": (NativeParam("RTL_DESCEND_ALT", 1, "m"),),
    "land_delay_s": (NativeParam("RTL_LAND_DELAY", 1, "s"),),
}


def consistency_warnings(
    final: Mapping[str, Value], vehicle_type: str | None, release: Release | None = None
) -> list[str]:
    """Combinations PX4 accepts but that rarely mean what the crew wants."""
    warnings: list[str] = []
    rel = PX4_CATALOGUE.clamp_release(release)
    ret = final.get("RTL_RETURN_ALT")
    des = final.get("RTL_DESCEND_ALT")
    if ret is not None and des is not None and float(des) > float(ret):
        if rel >= (1, 12):
            effect = (
                f"PX4 {release_text(rel)} descends to min(descend, return altitude), so "
                "the descend altitude has no effect"
            )
        else:
            effect = "PX4 up to 1.11 never returns below the descend altitude, so it climbs to it"
        warnings.append(
            f"RTL_DESCEND_ALT {float32_text(float(des))} m is above RTL_RETURN_ALT "
            f"{float32_text(float(ret))} m: {effect}"
        )
    delay = final.get("RTL_LAND_DELAY")
    if delay is not None and float(delay) < 0 and vehicle_type in ("mc", "vtol"):
        what = "multicopter" if vehicle_type == "mc" else "VTOL (landing as multicopter)"
        warnings.append(
            f"RTL_LAND_DELAY {float32_text(float(delay))} on a {what}: it hovers over home "
            "until the battery runs out and never lands by itself"
        )
    cone = final.get("RTL_CONE_ANG")
    if cone is not None and int(cone) == 90 and vehicle_type in ("mc", "vtol"):
        warnings.append(
            "RTL_CONE_ANG 90: a multicopter returns at its current altitude however low it is"
        )
    return warnings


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
    px4_custom_modes=True,
    flies_px4_rules=True,
    status_param_names=(*RETURN_PARAM_NAMES, "COM_RC_OVERRIDE"),
    skips_missing_params=True,
    rc_override_param="COM_RC_OVERRIDE",
    profile_warnings=consistency_warnings,
    warning_param_names=("RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY"),
)
