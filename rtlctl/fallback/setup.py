"""What the fallback needs to know before it flies: the rule, the parameters, the loss action.

Read once, before the first setpoint: nothing here runs on the setpoint loop. Parameters come
from the vehicle; a vehicle that has none of the return parameters (a custom firmware without
Return) gets them from `--profile FILE` or the seed page's defaults, and the result says which,
because the dashboard must show the user where the numbers came from.
"""

from __future__ import annotations

import asyncio
from collections.abc import Mapping
from typing import TYPE_CHECKING, Protocol

from rtlctl.errors import RtlctlError
from rtlctl.fallback.safety import LinkLossAction, link_loss_warnings
from rtlctl.returnlogic import ReturnParams, Rule, rule_for_version

if TYPE_CHECKING:
    from rtlctl.vehicle import ParamValue, VehicleInfo

RETURN_PARAM_NAMES = (*ReturnParams.PX4_NAMES, "RTL_LOITER_RAD", "NAV_LOITER_RAD")
EXTRA_PARAM_NAMES = (
    "MPC_XY_CRUISE",
    "MPC_LAND_SPEED",
    "FW_AIRSPD_TRIM",
    "COM_RC_OVERRIDE",
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "BAT_CRIT_THR",
)
FALLBACK_PARAM_NAMES = RETURN_PARAM_NAMES + EXTRA_PARAM_NAMES


class ParamReader(Protocol):
    async def get_all_params(self) -> dict[str, ParamValue]: ...

    async def get_param(self, name: str, type_: None = None) -> ParamValue: ...


def choose_rule(info: VehicleInfo | None, requested: Rule | None) -> Rule:
    """--rule wins; else a PX4 of known release flies that release's rule; else the seed page."""
    if requested is not None:
        return requested
    if info is not None and info.autopilot == "PX4" and info.flight_sw_version:
        rule = rule_for_version(info.flight_sw_version)
        if rule is not None:
            return rule
    return Rule.SEED


async def read_fallback_params(vehicle: ParamReader) -> dict[str, float]:
    """The parameters the fallback reads, by PX4 name; names the vehicle lacks are absent.

    One PARAM_REQUEST_LIST where it works (milliseconds on a good link); if the list fails
    (a lossy radio), the names one by one, in parallel.
    """
    try:
        everything = await vehicle.get_all_params()
        return {n: float(everything[n].value) for n in FALLBACK_PARAM_NAMES if n in everything}
    except RtlctlError:
        pass

    async def one(name: str) -> tuple[str, float | None]:
        try:
            return name, float((await vehicle.get_param(name)).value)
        except RtlctlError:
            return name, None

    pairs = await asyncio.gather(*(one(n) for n in FALLBACK_PARAM_NAMES))
    return {n: v for n, v in pairs if v is not None}


def profile_values(path: str) -> dict[str, float]:
    """PX4-named values from a profile file (YAML, QGC .params or MAVProxy), validated."""
    from rtlctl.params.formats import read_profile
    from rtlctl.params.validate import validate_offline

    targets = validate_offline(read_profile(path).settings())
    return {t.name: float(t.value) for t in targets}


def return_params_from(
    vehicle_values: Mapping[str, float], profile: Mapping[str, float] | None, profile_label: str
) -> tuple[ReturnParams, str]:
    """Pure: the parameters to fly and a one-line description of where they came from."""
    have = [n for n in RETURN_PARAM_NAMES if n in vehicle_values]
    if have:
        base = ReturnParams.from_px4(profile) if profile else ReturnParams()
        params = ReturnParams.from_px4(vehicle_values, base=base)
        missing = [n for n in ReturnParams.PX4_NAMES if n not in vehicle_values]
        if not missing:
            return params, "vehicle parameters"
        fill = profile_label if profile else "seed-page defaults"
        return params, f"vehicle parameters ({', '.join(missing)} from {fill})"
    if profile:
        return ReturnParams.from_px4(profile), (
            f"{profile_label} (the vehicle has no return parameters)"
        )
    return ReturnParams(), "seed-page defaults (the vehicle has no return parameters)"


async def load_return_params(vehicle: ParamReader, profile: str | None) -> tuple[ReturnParams, str]:
    """The vehicle's return parameters; where it has none, `profile` or the seed defaults."""
    values = await read_fallback_params(vehicle)
    prof = profile_values(profile) if profile else None
    return return_params_from(values, prof, f"profile {profile}")


def loss_action_from(values: Mapping[str, float]) -> LinkLossAction:
    timeout = values.get("COM_OF_LOSS_T")
    action = values.get("COM_OBL_RC_ACT")
    return LinkLossAction(timeout, None if action is None else round(action))


async def pre_flight_warnings(vehicle: ParamReader) -> list[str]:
    """What the vehicle does if rtlctl's setpoints stop (COM_OF_LOSS_T, COM_OBL_RC_ACT), loud
    for Disarm and Terminate, and how the sticks take over; say it before the first setpoint."""
    values = await read_fallback_params(vehicle)
    override = values.get("COM_RC_OVERRIDE")
    return link_loss_warnings(
        loss_action_from(values), None if override is None else round(override)
    )
