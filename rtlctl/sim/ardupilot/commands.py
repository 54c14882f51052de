"""MAV_CMD handling with ArduCopter 4.6's effects and COMMAND_ACK results.

ArduPilot answers a refusal with MAV_RESULT_FAILED (and a STATUSTEXT saying why), not PX4's
TEMPORARILY_REJECTED; a mode is chosen by number (DO_SET_MODE param2 with the custom-mode flag in
param1, or a SET_MODE message, which is never acked); takeoff works only armed on the ground in
a mode with a user takeoff (MAVSDK switches to GUIDED first); DO_REPOSITION flies in GUIDED.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from rtlctl.sim.ardupilot.autopilot import ArduCopterAutopilot
from rtlctl.sim.ardupilot.modes import CopterMode, copter_mode
from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.commands import (
    _GLOBAL_REL_FRAMES,
    ACCEPTED,
    FAILED,
    FORCE_MAGIC,
    UNSUPPORTED,
    Command,
    CommandHandler,
)
from rtlctl.sim.offboard import Setpoint, SetpointKind

SEV_WARNING = 4
CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
REPOSITION_CHANGE_MODE = 1  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE

_UNSUPPORTED_HERE = (
    mavlink.MAV_CMD_DO_VTOL_TRANSITION,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM,  # a mission item on ArduCopter, not a command
)


def _finite(x: float) -> bool:
    return math.isfinite(x)


class ArduCommandHandler(CommandHandler):
    def __init__(
        self,
        ap: Autopilot,
        *,
        send_message: Callable[[int], bool],
        set_interval: Callable[[int, float], bool],
        send_modes: Callable[[int], bool] | None = None,
    ) -> None:
        super().__init__(ap, send_message=send_message, set_interval=set_interval)
        assert isinstance(ap, ArduCopterAutopilot)
        self.copter = ap
        for cmd in _UNSUPPORTED_HERE:
            self._handlers.pop(cmd, None)
        self._handlers.update({
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink.MAV_CMD_NAV_LAND: lambda _c: self._enter_copter(CopterMode.LAND),
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda _c: self._enter_copter(CopterMode.RTL),
            mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
        })

    # -- modes -----------------------------------------------------------------------------
    def _enter_copter(self, want: CopterMode) -> int:
        ap = self.copter
        why = ap.mode_refusal(want)
        if why is not None:
            ap.say(why, SEV_WARNING)
            return FAILED
        ap.set_copter_mode(want)
        return ACCEPTED

    def _set_mode(self, cmd: Command) -> int:
        base = int(cmd.p(1)) if _finite(cmd.p(1)) else 0
        if not base & CUSTOM_MODE_ENABLED:
            return UNSUPPORTED  # ArduPilot cannot map a bare base_mode to a flight mode
        number = int(cmd.p(2)) if _finite(cmd.p(2)) else -1
        return self._by_number(number)

    def _by_number(self, number: int) -> int:
        want = copter_mode(number)
        if want is None:
            self.copter.say(f"No such mode {number}", SEV_WARNING)
            return FAILED
        return self._enter_copter(want)

    def set_mode_message(self, base_mode: int, custom_mode: int) -> None:
        """SET_MODE: the same mode change as DO_SET_MODE, but ArduPilot never acks it."""
        if base_mode & CUSTOM_MODE_ENABLED:
            result = self._by_number(custom_mode)
            self.copter.log(f"set_mode {custom_mode} -> {'ok' if result == ACCEPTED else 'failed'}")

    # -- arming and takeoff ----------------------------------------------------------------
    def _arm_disarm(self, cmd: Command) -> int:
        ap = self.copter
        force = _finite(cmd.p(2)) and int(cmd.p(2)) == FORCE_MAGIC
        if cmd.p(1) >= 0.5:
            if ap.armed:
                return ACCEPTED
            why = None if force else ap.arm_refusal()
            if why is not None:
                ap.say(why, SEV_WARNING)
                return FAILED
            ap.arm()
            return ACCEPTED
        if not ap.armed:
            return ACCEPTED
        if not ap.landed and not force:
            ap.say("Disarm: vehicle is flying", SEV_WARNING)
            return FAILED
        ap.disarm()
        return ACCEPTED

    def _takeoff(self, cmd: Command) -> int:
        ap = self.copter
        alt = cmd.p(7)
        if not ap.armed or not ap.landed or not ap.copter_mode.has_user_takeoff:
            return FAILED
        if not _finite(alt) or alt <= 0:
            return FAILED
        ap.start_takeoff(ap.home.up + alt)
        return ACCEPTED

    # -- guided ----------------------------------------------------------------------------
    def _reposition(self, cmd: Command) -> int:
        ap = self.copter
        flags = int(cmd.p(2)) if _finite(cmd.p(2)) else 0
        if ap.copter_mode is not CopterMode.GUIDED:
            if not flags & REPOSITION_CHANGE_MODE:
                return FAILED
            if self._enter_copter(CopterMode.GUIDED) != ACCEPTED:
                return FAILED
        if ap.landed or not ap.position_valid:
            return FAILED
        lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
        if not (_finite(lat) and _finite(lon)):
            return FAILED
        if not _finite(alt):
            up = ap.model.state.up
        elif cmd.frame in _GLOBAL_REL_FRAMES:
            up = ap.home.up + alt
        else:
            up = alt - ap.alt0
        n, e, _ = ap.to_local(lat, lon, ap.alt0)
        ap.offboard.record(ap.wall, Setpoint(SetpointKind.POSITION, n, e, up))
        speed = cmd.p(1)
        if _finite(speed) and speed > 0:
            ap.speed_override = speed
        return ACCEPTED

    def _change_speed(self, cmd: Command) -> int:
        speed = cmd.p(2)
        if _finite(speed) and speed > 0:
            self.copter.speed_override = speed
        return ACCEPTED
