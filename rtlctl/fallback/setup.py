"""What the fallback says before it flies: where its parameters came from, what a lost link does.

Pure, and fed the parameter values `return` has already read (one list request for the plan and
the fallback together): nothing here reads the vehicle, and nothing here runs on the setpoint
loop. The rule and the plan are `planning.build_report`'s, the same path `plan` shows.
"""

from __future__ import annotations

from collections.abc import Mapping

from rtlctl.fallback.safety import LinkLossAction, link_loss_warnings
from rtlctl.returnlogic import ReturnParams, Rule


def params_source(values: Mapping[str, float], rule: Rule) -> str:
    """Where the fallback's return parameters came from, for the dashboard (issue 5)."""
    missing = [n for n in ReturnParams.PX4_NAMES if n not in values]
    if not missing:
        return "vehicle parameters"
    if len(missing) == len(ReturnParams.PX4_NAMES):
        return f"{rule.label} defaults (the vehicle has no Return parameters)"
    return f"vehicle parameters, {rule.label} defaults for {', '.join(missing)}"


def loss_action_from(values: Mapping[str, float]) -> LinkLossAction:
    timeout = values.get("COM_OF_LOSS_T")
    action = values.get("COM_OBL_RC_ACT")
    return LinkLossAction(timeout, None if action is None else round(action))


def fallback_warnings(values: Mapping[str, float]) -> list[str]:
    """What the vehicle does if rtlctl's setpoints stop (COM_OF_LOSS_T, COM_OBL_RC_ACT), loud
    for Disarm and Terminate, and how the sticks take over; said before the first setpoint."""
    override = values.get("COM_RC_OVERRIDE")
    return link_loss_warnings(
        loss_action_from(values), None if override is None else round(override)
    )
