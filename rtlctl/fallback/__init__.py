"""The offboard fallback: rtlctl flies the return itself when the autopilot lacks Return.

`setpoints` (pure: plan + phase + position → setpoint), `safety` (pure: may it start, must it
stop, what a lost link does), `setup` (rule and parameters, read once), `executor` (the loop).
"""

from __future__ import annotations

from rtlctl.fallback.executor import FallbackResult, OffboardReturn
from rtlctl.fallback.safety import LinkLossAction, link_loss_warnings
from rtlctl.fallback.setpoints import Setpoint, Track
from rtlctl.fallback.setup import (
    choose_rule,
    load_return_params,
    pre_flight_warnings,
    read_fallback_params,
    return_params_from,
)

__all__ = [
    "FallbackResult",
    "LinkLossAction",
    "OffboardReturn",
    "Setpoint",
    "Track",
    "choose_rule",
    "link_loss_warnings",
    "load_return_params",
    "pre_flight_warnings",
    "read_fallback_params",
    "return_params_from",
]
