"""The autopilot families rtlctl knows, and the one gate every vehicle command passes.

`require(info, command)` is called right after identifying the vehicle and before anything is
sent: an autopilot rtlctl does not fully support, or a command it cannot do right there, is
refused with exit 9 naming the autopilot — never half-done and reported as configured.
"""

from __future__ import annotations

from typing import Protocol

from rtlctl.base.errors import UnsupportedAutopilotError
from rtlctl.base.paramcodec import C_CAST, ParamEncoding
from rtlctl.core.autopilots.ardupilot import ARDUPILOT
from rtlctl.core.autopilots.base import Autopilot, Command, IntEncoding
from rtlctl.core.autopilots.px4 import PX4

FAMILIES: tuple[Autopilot, ...] = (PX4, ARDUPILOT)
_BY_NAME = {a.family: a for a in FAMILIES}


class Identity(Protocol):
    """What rtlctl learnt of the vehicle (rtlctl.vehicle.VehicleInfo has these)."""

    @property
    def autopilot(self) -> str: ...
    @property
    def vehicle_type(self) -> str: ...
    @property
    def release(self) -> str | None: ...


def autopilot_for(name: str) -> Autopilot | None:
    """The family named by VehicleInfo.autopilot ("PX4", "ArduPilot"); None for any other."""
    return _BY_NAME.get(name)


def param_encoding_for(name: str) -> ParamEncoding:
    """How `name`'s integers travel: its family's encoding; MAVLink's own (the C cast) for an
    autopilot rtlctl does not know."""
    family = autopilot_for(name)
    return family.param_encoding if family is not None else C_CAST


def describe(info: Identity) -> str:
    """"ArduCopter 4.6.3", "PX4 1.16.0", or what the heartbeat said for an unknown autopilot."""
    family = autopilot_for(info.autopilot)
    if family is None:
        return f"autopilot '{info.autopilot}'"
    return family.label(info.vehicle_type, info.release)


def require(info: Identity, command: Command) -> Autopilot:
    """The vehicle's family, when `command` is done right on it; else UnsupportedAutopilotError
    (exit 9). Call before sending anything."""
    family = autopilot_for(info.autopilot)
    if family is None:
        raise UnsupportedAutopilotError(
            f"`rtlctl {command}` refused: {describe(info)} is not an autopilot rtlctl supports "
            "(PX4 and ArduCopter); nothing was sent — use that autopilot's own ground station"
        )
    if not family.supports(info.vehicle_type, command):
        raise UnsupportedAutopilotError(
            f"`rtlctl {command}` is not supported on {describe(info)} ({info.vehicle_type}) yet; "
            f"nothing was sent — use that autopilot's own ground station for it "
            "(`rtlctl status` works on it)"
        )
    return family


__all__ = [
    "ARDUPILOT",
    "FAMILIES",
    "PX4",
    "Autopilot",
    "Command",
    "Identity",
    "IntEncoding",
    "autopilot_for",
    "describe",
    "param_encoding_for",
    "require",
]
