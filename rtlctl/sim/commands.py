"""MAV_CMD handling: each command's effect and the COMMAND_ACK result PX4 would give.

Results follow PX4 1.16's commander: a mode it cannot enter now → TEMPORARILY_REJECTED, a
command it does not implement → UNSUPPORTED, an autopilot built without Return (`--no-rtl`) →
UNSUPPORTED for Return requests.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.modes import Mode
from rtlctl.sim.standard_modes import MSG_ID_AVAILABLE_MODES

ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED: int = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED: int = mavlink.MAV_RESULT_DENIED
UNSUPPORTED: int = mavlink.MAV_RESULT_UNSUPPORTED
FAILED: int = mavlink.MAV_RESULT_FAILED

FORCE_MAGIC = 21196

_GLOBAL_AMSL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
_GLOBAL_REL_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)


@dataclass(frozen=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised: lat/lon in degrees when it carries a position."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int = mavlink.MAV_FRAME_GLOBAL
    is_int: bool = False

    def p(self, i: int) -> float:
        return self.params[i - 1]

    @property
    def name(self) -> str:
        entry = mavlink.enums["MAV_CMD"].get(self.command)
        return entry.name if entry is not None else f"MAV_CMD_{self.command}"


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(result)


def _finite(x: float) -> bool:
    return math.isfinite(x)


class CommandHandler:
    """Executes commands on the autopilot. `send_message(msg_id)` answers REQUEST_MESSAGE;
    `send_modes(mode_index)` answers REQUEST_MESSAGE(AVAILABLE_MODES, mode_index)."""

    def __init__(
        self,
        ap: Autopilot,
        *,
        send_message: Callable[[int], bool],
        set_interval: Callable[[int, float], bool],
        send_modes: Callable[[int], bool] | None = None,
    ) -> None:
        self.ap = ap
        self._send_message = send_message
        self._set_interval = set_interval
        self._send_modes = send_modes
        self._handlers: dict[int, Callable[[Command], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._return,
            mavlink.MAV_CMD_DO_SET_MODE: self._set_mode,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_DO_VTOL_TRANSITION: self._vtol_transition,
            mavlink.MAV_CMD_DO_SET_HOME: self._set_home,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            mavlink.MAV_CMD_DO_FLIGHTTERMINATION: self._terminate,
            mavlink.MAV_CMD_NAV_LOITER_UNLIM: self._loiter,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_version,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._get_home,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._message_interval,
        }

    def set_mode_message(self, base_mode: int, custom_mode: int) -> None:
        """A SET_MODE message (not a command, never acked): the PX4 sim ignores it."""

    def handle(self, cmd: Command) -> int:
        handler = self._handlers.get(cmd.command)
        if handler is None:
            return UNSUPPORTED
        return handler(cmd)

    # -- arming ----------------------------------------------------------------------------
    def _arm_disarm(self, cmd: Command) -> int:
        ap = self.ap
        force = int(cmd.p(2)) == FORCE_MAGIC if _finite(cmd.p(2)) else False
        if cmd.p(1) >= 0.5:
            if ap.armed:
                return ACCEPTED
            if not force:
                if not ap.landed:
                    return TEMPORARILY_REJECTED
                if ap.mode.needs_position and not ap.position_valid:
                    ap.say("Arming denied: no valid position", 4)
                    return TEMPORARILY_REJECTED
                if ap.failsafe == "battery" or ap.battery_pct < float(
                    ap.params.get("BAT_CRIT_THR")
                ) * 100:
                    ap.say("Arming denied: battery critical", 4)
                    return TEMPORARILY_REJECTED
            ap.arm()
            return ACCEPTED
        if not ap.armed:
            return ACCEPTED
        if not ap.landed and not force:
            ap.say("Disarming denied: not landed", 4)
            return TEMPORARILY_REJECTED
        ap.disarm()
        return ACCEPTED

    # -- modes -----------------------------------------------------------------------------
    def _takeoff(self, cmd: Command) -> int:
        ap = self.ap
        if not ap.position_valid:
            return TEMPORARILY_REJECTED
        alt = cmd.p(7)
        if _finite(alt):
            up = ap.to_local(ap.lat0, ap.lon0, alt)[2]
        else:
            up = ap.home.up + float(ap.params.get("MIS_TAKEOFF_ALT"))
        up = max(up, ap.model.state.up)
        ap.start_takeoff(up)
        return ACCEPTED

    def _land(self, cmd: Command) -> int:
        ap = self.ap
        if not ap.land_available:
            return UNSUPPORTED
        ap.set_mode(Mode.LAND)  # PX4 lands without a position too: straight down
        return ACCEPTED

    def _return(self, cmd: Command) -> int:
        return self._enter(Mode.RETURN)

    def _loiter(self, cmd: Command) -> int:
        return self._enter(Mode.HOLD)

    def _set_mode(self, cmd: Command) -> int:
        main = int(cmd.p(2)) if _finite(cmd.p(2)) else 0
        sub = int(cmd.p(3)) if _finite(cmd.p(3)) else 0
        mode = Mode.from_main_sub(main, sub)
        if mode is None:
            return UNSUPPORTED if main not in (1, 2, 3, 4, 5, 6, 7, 8) else TEMPORARILY_REJECTED
        return self._enter(mode)

    def _enter(self, mode: Mode) -> int:
        ap = self.ap
        if mode is Mode.RETURN:
            if ap.cfg.no_rtl:
                return UNSUPPORTED
            if not ap.position_valid or not ap.home.valid:
                ap.say("Return mode not available: no home position", 4)
                return TEMPORARILY_REJECTED
        if mode is Mode.LAND and not ap.land_available:
            return UNSUPPORTED
        if mode is Mode.OFFBOARD:
            return ACCEPTED if ap.request_offboard() else TEMPORARILY_REJECTED
        if mode.needs_position and not ap.position_valid:
            return TEMPORARILY_REJECTED
        if mode is Mode.MISSION:
            ap.say("Mission mode not available: no valid mission", 4)
            return TEMPORARILY_REJECTED
        if mode is Mode.TAKEOFF:
            ap.start_takeoff(ap.home.up + float(ap.params.get("MIS_TAKEOFF_ALT")))
            return ACCEPTED
        if mode is Mode.RETURN and ap.mode is Mode.RETURN and ap.ret.active:
            return ACCEPTED  # already returning: PX4 does not restart the return
        ap.set_mode(mode)
        return ACCEPTED

    def _reposition(self, cmd: Command) -> int:
        ap = self.ap
        if not ap.position_valid:
            return TEMPORARILY_REJECTED
        if ap.landed:
            return TEMPORARILY_REJECTED
        s = ap.model.state
        lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
        cur_lat, cur_lon, _cur_alt = ap.global_position()
        if not (_finite(lat) and _finite(lon)) or (lat == 0 and lon == 0 and cmd.is_int):
            lat, lon = cur_lat, cur_lon
        if not _finite(alt):
            up = s.up
        elif cmd.frame in _GLOBAL_REL_FRAMES:
            up = ap.home.up + alt
        else:
            up = alt - ap.alt0
        n, e, _ = ap.to_local(lat, lon, ap.alt0)
        ap.set_mode(Mode.HOLD)
        ap.hold_point = (n, e, up)
        speed = cmd.p(1)
        if _finite(speed) and speed > 0:
            ap.speed_override = speed
        return ACCEPTED

    def _vtol_transition(self, cmd: Command) -> int:
        ap = self.ap
        if ap.cfg.vehicle != "vtol":
            return UNSUPPORTED
        want = int(cmd.p(1)) if _finite(cmd.p(1)) else 0
        if want not in (mavlink.MAV_VTOL_STATE_MC, mavlink.MAV_VTOL_STATE_FW):
            return DENIED
        if ap.landed:
            return TEMPORARILY_REJECTED
        to_fw = want == mavlink.MAV_VTOL_STATE_FW
        if ap.model.start_transition(to_fw):
            ap.log(f"vtol transition {'FW' if to_fw else 'MC'}")
            if ap.mode in (Mode.HOLD, Mode.POSCTL, Mode.ALTCTL):
                ap.hold_point = ap.stop_point()
        return ACCEPTED

    def _set_home(self, cmd: Command) -> int:
        ap = self.ap
        if int(cmd.p(1)) == 1 if _finite(cmd.p(1)) else False:
            if not ap.position_valid:
                return TEMPORARILY_REJECTED
            s = ap.model.state
            ap.home.n, ap.home.e, ap.home.up = s.n, s.e, s.up
        else:
            lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
            if not (_finite(lat) and _finite(lon) and _finite(alt)):
                return DENIED
            ap.home.n, ap.home.e, ap.home.up = ap.to_local(lat, lon, alt)
        ap.home.valid = True
        return ACCEPTED

    def _change_speed(self, cmd: Command) -> int:
        speed = cmd.p(2)
        if _finite(speed) and speed > 0:
            self.ap.speed_override = speed
        return ACCEPTED

    def _terminate(self, cmd: Command) -> int:
        if cmd.p(1) > 0.5:
            self.ap.say("Flight termination active", 2)
            self.ap.disarm()
        return ACCEPTED

    # -- messages --------------------------------------------------------------------------
    def _request_message(self, cmd: Command) -> int:
        msg_id = int(cmd.p(1)) if _finite(cmd.p(1)) else -1
        if msg_id == MSG_ID_AVAILABLE_MODES and self._send_modes is not None:
            index = round(cmd.p(2)) if _finite(cmd.p(2)) else 0
            return ACCEPTED if self._send_modes(index) else DENIED
        return ACCEPTED if self._send_message(msg_id) else DENIED

    def _request_version(self, cmd: Command) -> int:
        self._send_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return ACCEPTED

    def _get_home(self, cmd: Command) -> int:
        return ACCEPTED if self._send_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION) else FAILED

    def _message_interval(self, cmd: Command) -> int:
        msg_id = int(cmd.p(1)) if _finite(cmd.p(1)) else -1
        interval = cmd.p(2) if _finite(cmd.p(2)) else 0.0
        return ACCEPTED if self._set_interval(msg_id, interval) else DENIED


def from_command_long(msg: Any) -> Command:
    p = msg
    params = (p.param1, p.param2, p.param3, p.param4, p.param5, p.param6, p.param7)
    return Command(int(p.command), tuple(float(v) for v in params), mavlink.MAV_FRAME_GLOBAL)  # type: ignore[arg-type]


def from_command_int(msg: Any) -> Command:
    p = msg
    frame = int(p.frame)
    global_frame = frame in _GLOBAL_AMSL_FRAMES or frame in _GLOBAL_REL_FRAMES
    scale = 1e-7 if global_frame else 1e-4
    params = (p.param1, p.param2, p.param3, p.param4, p.x * scale, p.y * scale, p.z)
    return Command(int(p.command), tuple(float(v) for v in params), frame, True)  # type: ignore[arg-type]
