"""What the fallback says before it flies: where its parameters came from, what a lost link does.

Pure, and fed the parameter values `return` has already read (one list request for the plan and
the fallback together): nothing here reads the vehicle, and nothing here runs on the setpoint
loop. The rule and the plan are `planning.build_report`'s, the same path `plan` shows.
"""

from __future__ import annotations

from collections.abc import Mapping

from rtlctl.core.returnlogic import ReturnParams, Rule
from rtlctl.fallback.safety import LinkLossAction, link_loss_warnings


def params_source(values: Mapping[str, float], rule: Rule) -> str:
    """Where the fallback's return parameters came from, for the dashboard (issue 5)."""
    names = tuple(ReturnParams.PX4_NAMES) if rule.is_px4 else ARDUCOPTER_CORE
    missing = [n for n in names if n not in values and n + "_M" not in values]
    if not missing:
        return "vehicle parameters"
    if len(missing) == len(names):
        return f"{rule.label} defaults (the vehicle has no Return parameters)"
    return f"vehicle parameters, {rule.label} defaults for {', '.join(missing)}"


def loss_action_from(values: Mapping[str, float]) -> LinkLossAction:
    timeout = values.get("COM_OF_LOSS_T")
    action = values.get("COM_OBL_RC_ACT")
    return LinkLossAction(timeout, None if action is None else round(action))


# ArduCopter's return parameters by their 4.6 names (4.7's are these + "_M" where renamed)
ARDUCOPTER_CORE = ("RTL_ALT", "RTL_CLIMB_MIN", "RTL_CONE_SLOPE", "RTL_ALT_FINAL", "RTL_LOIT_TIME")


def fallback_warnings(values: Mapping[str, float], rule: Rule | None = None) -> list[str]:
    """What the vehicle does if rtlctl's setpoints stop (COM_OF_LOSS_T, COM_OBL_RC_ACT), loud
    for Disarm and Terminate, and how the sticks take over; said before the first setpoint."""
    if rule is not None and not rule.is_px4:
        return arducopter_fallback_warnings(values)
    override = values.get("COM_RC_OVERRIDE")
    return link_loss_warnings(
        loss_action_from(values), None if override is None else round(override)
    )


def arducopter_fallback_warnings(values: Mapping[str, float]) -> list[str]:
    """ArduCopter flies the fallback in GUIDED: without setpoints it keeps the last target (it
    hovers), and only its GCS failsafe (FS_GCS_ENABLE) acts on a lost ground station."""
    fs = values.get("FS_GCS_ENABLE")
    action = {0: "nothing (disabled)", 1: "RTL", 3: "SmartRTL or RTL", 4: "SmartRTL or Land",
              5: "Land", 6: "Auto DO_LAND_START or RTL", 7: "Brake or Land"}
    what = "unknown (FS_GCS_ENABLE not found)" if fs is None else action.get(
        round(fs), f"FS_GCS_ENABLE {fs:g}")
    return [
        "Link loss: in GUIDED the vehicle holds the last setpoint it got; when it stops hearing "
        f"the ground station its GCS failsafe does {what}.",
        "Sticks: rtlctl watches them and hands the vehicle to LOITER when they move (never "
        "BRAKE, after which ArduCopter refuses to arm until GUIDED).",
    ]
