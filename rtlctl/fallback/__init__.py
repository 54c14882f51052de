"""The offboard fallback: rtlctl flies the return itself when the autopilot lacks Return.

`setpoints` (pure: plan + phase + position → setpoint), `safety` (pure: may it start, must it
stop, what a lost link does), `setup` (pure: where the parameters came from, the link-loss
warnings), `executor` (the loop).
"""

from __future__ import annotations

from rtlctl.fallback.executor import FallbackResult, OffboardReturn
from rtlctl.fallback.safety import LinkLossAction, link_loss_warnings
from rtlctl.fallback.setpoints import Setpoint, Track
from rtlctl.fallback.setup import fallback_warnings, loss_action_from, params_source

__all__ = [
    "FallbackResult",
    "LinkLossAction",
    "OffboardReturn",
    "Setpoint",
    "Track",
    "fallback_warnings",
    "link_loss_warnings",
    "loss_action_from",
    "params_source",
]
