"""The messages the simulated PX4 sends, and when (in wall time, per link).

Streams run on the wall clock whatever the speedup, so MAVSDK sees PX4's usual rates; timestamps
inside the messages are simulated boot time, as PX4 SITL's lockstep clock would give.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.modes import Mode
from rtlctl.sim.params import ParamStore

M = mavlink

# Default stream rates (Hz), close to PX4's onboard/normal MAVLink modes.
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_ALTITUDE: 2.0,
    M.MAVLINK_MSG_ID_RC_CHANNELS: 0.0,  # on once the pilot has touched the sticks
}

# Standard VTOL is MAV_TYPE_VTOL_FIXEDROTOR (22); this pymavlink still calls it RESERVED2.
MAV_TYPES = {"mc": M.MAV_TYPE_QUADROTOR, "fw": M.MAV_TYPE_FIXED_WING, "vtol": 22}

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_AHRS
)


def _i32(x: float) -> int:
    return max(-(2**31), min(2**31 - 1, round(x)))


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


MAX_CATCH_UP = 8  # messages of one stream in one pass at most (a 100 Hz stream, 80 ms late)


class StreamSchedule:
    """Per-link stream intervals (SET_MESSAGE_INTERVAL applies to the link that asked)."""

    defaults: dict[int, float] = DEFAULT_RATES_HZ  # the autopilot's boot rates

    def __init__(self, now: float) -> None:
        self.rates = dict(self.defaults)
        self.next_due: dict[int, float] = {mid: now for mid in self.rates}

    def use_rates(self, rates: dict[int, float], now: float) -> None:
        """Boot with exactly these rates instead (`--stream onboard|normal`; the others off):
        they become the defaults that a SET_MESSAGE_INTERVAL of 0 returns to."""
        self.defaults = {**{mid: 0.0 for mid in self.defaults}, **rates}
        self.rates = dict(self.defaults)
        self.next_due = {mid: now for mid in self.rates}

    def request_data_stream(self, stream_id: int, rate_hz: float, start: bool, now: float) -> None:
        """REQUEST_DATA_STREAM: PX4 ignores it (ArduPilot's schedule overrides this)."""

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        if msg_id not in self.defaults or msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return bool(msg_id == M.MAVLINK_MSG_ID_HEARTBEAT)
        if interval_us < 0:
            self.rates[msg_id] = 0.0
        elif interval_us == 0:
            self.rates[msg_id] = self.defaults[msg_id]
        else:
            self.rates[msg_id] = min(1e6 / interval_us, 100.0)
        self.next_due[msg_id] = now
        return True

    def enable(self, msg_id: int, hz: float, now: float) -> None:
        if self.rates.get(msg_id, 0.0) <= 0.0:
            self.rates[msg_id] = hz
            self.next_due[msg_id] = now

    def due(self, now: float) -> list[tuple[int, int]]:
        """(message id, how many) due by `now`: a stream faster than the loop's passes is
        sent several to a pass (scheduled by time, not capped by the tick), up to
        MAX_CATCH_UP; a stream further behind (a stall) starts again from now."""
        out: list[tuple[int, int]] = []
        for mid, hz in self.rates.items():
            if hz <= 0:
                continue
            nxt = self.next_due[mid]
            if now >= nxt:
                period = 1.0 / hz
                n = int((now - nxt) / period) + 1
                if n > MAX_CATCH_UP:
                    n, nxt = MAX_CATCH_UP, now
                out.append((mid, n))
                self.next_due[mid] = nxt + n * period if n < MAX_CATCH_UP else now + period
        return out

    def next_time(self) -> float:
        times = [self.next_due[m] for m, hz in self.rates.items() if hz > 0]
        return min(times) if times else math.inf


class MessageBuilder:
    """Builds each message from the autopilot's state (one object per message per tick)."""

    def __init__(self, ap: Autopilot, params: ParamStore) -> None:
        self.ap = ap
        self.params = params
        self._text_id = 0  # STATUSTEXT.id of the last chunked text
        self._builders: dict[int, Callable[[], Any | None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_ALTITUDE: self.altitude,
            M.MAVLINK_MSG_ID_RC_CHANNELS: self.rc_channels,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        self._cache: dict[int, Any | None] = {}
        self._building: int | None = None  # the message id being built
        self._last_ms: dict[int, int] = {}  # time_boot_ms last sent, per message id

    def known(self, msg_id: int) -> bool:
        return msg_id in self._builders

    def add_builders(self, builders: dict[int, Callable[[], Any | None]]) -> None:
        self._builders.update(builders)

    def new_tick(self) -> None:
        self._cache.clear()

    def forget(self, msg_id: int) -> None:
        """Build `msg_id` afresh next time (a second one in the same pass)."""
        self._cache.pop(msg_id, None)

    def build(self, msg_id: int) -> Any | None:
        if msg_id not in self._cache:
            builder = self._builders.get(msg_id)
            self._building = msg_id
            self._cache[msg_id] = builder() if builder is not None else None
            self._building = None
        return self._cache[msg_id]

    # -- helpers ---------------------------------------------------------------------------
    def _boot_ms(self) -> int:
        """Simulated boot time; never the same twice for one message: at a very low --speedup
        simulated time may not move between two sends, and a running PX4's clock always does
        (a repeated time_boot_ms is how rtlctl tells a second source)."""
        ms = int(self.ap.sim_time * 1000)
        if self._building is not None:
            ms = max(ms, self._last_ms.get(self._building, -1) + 1)
            self._last_ms[self._building] = ms
        return ms & 0xFFFFFFFF

    def _boot_us(self) -> int:
        return int(self.ap.sim_time * 1e6)

    # -- messages --------------------------------------------------------------------------
    def heartbeat(self) -> Any:
        ap = self.ap
        # PX4 sets MANUAL_INPUT_ENABLED in the pilot's modes only (get_mavlink_navigation_mode;
        # measured on PX4 main: 157 in Return, 29 in Hold disarmed)
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ap.mode in (Mode.MANUAL, Mode.ALTCTL, Mode.POSCTL):
            base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if ap.mode is not Mode.MANUAL:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.mode.is_auto or ap.mode in (Mode.POSCTL, Mode.OFFBOARD):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.mode.is_auto or ap.mode is Mode.OFFBOARD:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.failsafe is not None:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            MAV_TYPES[ap.cfg.vehicle], M.MAV_AUTOPILOT_PX4, base, ap.mode.custom_mode, status, 3
        )

    def autopilot_version(self) -> Any:
        ap = self.ap
        custom = list(b"5a3c1f2e")
        uid = 0x3F5A000000000000 + ap.cfg.sysid
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, ap.cfg.flight_sw_version, 0, 0x040000FF, 0, custom, [0] * 8, [0] * 8,
            0, 0, uid, [0] * 18,
        )

    def sys_status(self) -> Any:
        ap = self.ap
        health = _SENSORS
        if not ap.position_valid:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if ap.rc_moved_wall is None:
            health &= ~M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        volts, amps = self._battery_electrics()
        return M.MAVLink_sys_status_message(
            _SENSORS, _SENSORS, health, 250, int(volts * 1000), int(amps * 100),
            round(ap.battery_pct), 0, 0, 0, 0, 0, 0,
        )

    def _battery_electrics(self) -> tuple[float, float]:
        ap = self.ap
        volts = 4 * (3.5 + 0.7 * ap.battery_pct / 100.0)
        if not ap.armed:
            amps = 0.4
        elif ap.landed:
            amps = 2.0
        else:
            amps = 9.0 if ap.cfg.vehicle == "fw" else 16.0
        return volts, amps

    def battery_status(self) -> Any:
        ap = self.ap
        volts, amps = self._battery_electrics()
        cell = int(volts / 4 * 1000)
        pct = ap.battery_pct
        if pct < float(self.params.get("BAT_EMERGEN_THR")) * 100:
            charge = M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        elif pct < float(self.params.get("BAT_CRIT_THR")) * 100 or ap.failsafe == "battery":
            charge = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif pct < float(self.params.get("BAT_LOW_THR")) * 100:
            charge = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge = M.MAV_BATTERY_CHARGE_STATE_OK
        capacity_mah = 5000.0
        consumed = int(capacity_mah * (100.0 - pct) / 100.0)
        time_remaining = int(capacity_mah * pct / 100.0 / 1000.0 / max(amps, 0.1) * 3600)
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
            [cell] * 4 + [65535] * 6, int(amps * 100), consumed, -1, round(pct),
            time_remaining, charge, [0, 0, 0, 0], 0, 0,
        )

    def extended_sys_state(self) -> Any:
        ap = self.ap
        vtol = ap.vtol_state if ap.cfg.vehicle == "vtol" else M.MAV_VTOL_STATE_UNDEFINED
        return M.MAVLink_extended_sys_state_message(vtol, ap.landed_state)

    def global_position_int(self) -> Any | None:
        ap = self.ap
        if not ap.position_valid:
            return None
        s = ap.model.state
        lat, lon, alt = ap.global_position()
        hdg = int(math.degrees(s.yaw) * 100) % 36000
        return M.MAVLink_global_position_int_message(
            self._boot_ms(), _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000),
            _i32(ap.alt_above_home_m() * 1000), _i16(s.vn * 100), _i16(s.ve * 100),
            _i16(-s.vu * 100), hdg,
        )

    def local_position_ned(self) -> Any:
        s = self.ap.model.state
        return M.MAVLink_local_position_ned_message(
            self._boot_ms(), s.n, s.e, -s.up, s.vn, s.ve, -s.vu
        )

    def attitude(self) -> Any:
        ap = self.ap
        s = ap.model.state
        roll = 0.0
        pitch = 0.0
        if ap.model.flies_as_plane:
            radius = abs(ap.model.loiter_radius())
            roll = math.atan(s.ground_speed**2 / (9.81 * radius)) if not ap.landed else 0.0
            pitch = math.atan2(s.vu, max(s.ground_speed, 1.0))
        else:
            pitch = -0.03 * s.ground_speed
        return M.MAVLink_attitude_message(self._boot_ms(), roll, pitch, s.yaw, 0.0, 0.0, 0.0)

    def vfr_hud(self) -> Any:
        ap = self.ap
        s = ap.model.state
        _lat, _lon, alt = ap.global_position()
        throttle = 0 if not ap.armed else (20 if ap.landed else 55)
        heading = int(math.degrees(s.yaw)) % 360
        return M.MAVLink_vfr_hud_message(
            s.ground_speed, s.ground_speed, heading, throttle, alt, s.vu
        )

    def gps_raw_int(self) -> Any:
        ap = self.ap
        s = ap.model.state
        lat, lon, alt = ap.global_position()
        g = ap.gps
        if ap.cfg.no_gps:
            return M.MAVLink_gps_raw_int_message(
                self._boot_us(), M.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, 65535, 65535, 65535, 65535, 0
            )
        cog = int(math.degrees(math.atan2(s.ve, s.vn)) * 100) % 36000
        return M.MAVLink_gps_raw_int_message(
            self._boot_us(), g.fix_type, _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000),
            min(65535, int(g.hdop * 100)), min(65535, int(g.hdop * 150)),
            int(s.ground_speed * 100), cog, g.satellites,
        )

    def home_position(self) -> Any | None:
        ap = self.ap
        if not ap.home.valid:
            return None
        lat, lon, alt = ap.home_global()
        hn, he, hup = ap.home_local()
        return M.MAVLink_home_position_message(
            _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), hn, he, -hup,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self._boot_us(),
        )

    def altitude(self) -> Any:
        ap = self.ap
        s = ap.model.state
        alt = ap.alt0 + s.up
        return M.MAVLink_altitude_message(
            self._boot_us(), alt, alt, s.up, ap.alt_above_home_m(), math.nan,
            s.up if s.up < 40 else math.nan,
        )

    def rc_channels(self) -> Any:
        ap = self.ap
        moving = ap.rc_moved_wall is not None and ap.wall - ap.rc_moved_wall < 1.0
        chans = [1500] * 18
        chans[2] = 1500  # throttle centred: hold altitude
        if moving:
            chans[0] = 1900  # roll deflected
            chans[1] = 1150  # pitch deflected
        return M.MAVLink_rc_channels_message(self._boot_ms(), 16, *chans, 200)

    def statustext(self, text: str, severity: int) -> list[Any]:
        """One STATUSTEXT, or several chunks (same id, chunk_seq 0, 1, …) for a text longer
        than the 50-byte field, as PX4 sends its long RTL messages; the last chunk is shorter
        than 50 bytes (empty if need be) so the receiver knows the text is complete."""
        data = text.encode()
        if len(data) <= 50:
            return [M.MAVLink_statustext_message(severity, data, 0, 0)]
        self._text_id = self._text_id % 65535 + 1
        pieces = [data[i : i + 50] for i in range(0, len(data), 50)]
        if len(pieces[-1]) == 50:
            pieces.append(b"")
        return [
            M.MAVLink_statustext_message(severity, piece, self._text_id, seq)
            for seq, piece in enumerate(pieces)
        ]

    def param_value(self, name: str, value: float | None = None) -> Any:
        """PARAM_VALUE for `name`, echoing `value` instead of the stored one if given."""
        p = self.params
        wire, mav_type = p.wire_value(name, value)
        return M.MAVLink_param_value_message(
            name.encode(), wire, mav_type, len(p), p.index_of(name)
        )
