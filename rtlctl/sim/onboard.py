"""PX4's "onboard" MAVLink stream, the load the API link (14540) carries (px4-reference.md §10).

PX4 main streams about 500 messages/s at rest on 14540: ATTITUDE 99 Hz, GLOBAL_POSITION_INT,
ATTITUDE_QUATERNION and HIGHRES_IMU 50 Hz, LOCAL_POSITION_NED and ODOMETRY 30 Hz, TIMESYNC,
ALTITUDE, VFR_HUD, SERVO_OUTPUT_RAW, ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED, DISTANCE_SENSOR
10 Hz, GPS_RAW_INT 8 Hz, SYS_STATUS 5 Hz, HEARTBEAT, EXTENDED_SYS_STATE, MISSION_CURRENT,
SYSTEM_TIME 1 Hz (plus ESC_INFO/ESC_STATUS 10 Hz from system id 0, which the sim leaves out:
no ground station acts on them). `rtlctl sim --stream onboard` sends these rates so that every
bench and test meets the real load; the filler messages are built from the model's state once
per tick and sent batched (one datagram per link per tick), so the sim stays cheap.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20 import development

if TYPE_CHECKING:
    from rtlctl.sim.telemetry import MessageBuilder

M = mavlink
D = development
STREAMS = ("onboard", "normal", "light")
MSG_ID_GNSS_INTEGRITY = D.MAVLINK_MSG_ID_GNSS_INTEGRITY  # development dialect, as PX4 main
MSG_ID_CURRENT_MODE = D.MAVLINK_MSG_ID_CURRENT_MODE

# Measured on PX4 main's SITL (SIH quad, at rest, 10 s): its API link, mavlink mode onboard
ONBOARD_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    M.MAVLINK_MSG_ID_TIMESYNC: 10.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_DISTANCE_SENSOR: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
    MSG_ID_GNSS_INTEGRITY: 1.0,
    M.MAVLINK_MSG_ID_OPEN_DRONE_ID_LOCATION: 1.0,
    M.MAVLINK_MSG_ID_OPEN_DRONE_ID_SYSTEM: 1.0,
    M.MAVLINK_MSG_ID_PING: 1.0,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    MSG_ID_CURRENT_MODE: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_VIBRATION: 0.5,
}

# The same SITL's ground-station link (mavlink mode normal): PX4's normal rates plus the
# `mavlink stream -r 50` lines of its etc/init.d-posix/px4-rc.mavlink (about 370 messages/s)
NORMAL_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 50.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 50.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    MSG_ID_GNSS_INTEGRITY: 1.0,
    M.MAVLINK_MSG_ID_OPEN_DRONE_ID_LOCATION: 1.0,
    M.MAVLINK_MSG_ID_OPEN_DRONE_ID_SYSTEM: 1.0,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    MSG_ID_CURRENT_MODE: 0.5,
    M.MAVLINK_MSG_ID_DISTANCE_SENSOR: 0.5,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_PING: 0.1,
    M.MAVLINK_MSG_ID_VIBRATION: 0.1,
}


def stream_rates(stream: str) -> dict[int, float] | None:
    """The boot rates of `stream`; None for the light default (telemetry.DEFAULT_RATES_HZ)."""
    return {"onboard": ONBOARD_RATES_HZ, "normal": NORMAL_RATES_HZ}.get(stream)


def resolve_stream(stream: str | None, gcs_ports: tuple[int, ...], api_port: int) -> str:
    """The stream a sim sends: as asked, else "onboard" on PX4's API port, "light" elsewhere.

    A named choice: unasked, a ground-station port gets the sim's light stream (about 44
    messages/s), not the ~370 of PX4 SITL's GCS link (`--stream normal`), so that many sims
    in the fast suite fit on two cores."""
    if stream is not None:
        return stream
    return "onboard" if gcs_ports and gcs_ports[0] == api_port else "light"


def _i32(x: float) -> int:
    return max(-(2**31), min(2**31 - 1, round(x)))


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def onboard_builders(b: MessageBuilder) -> dict[int, Callable[[], Any | None]]:
    """The messages only the onboard stream carries, built from `b`'s autopilot state."""
    nan = math.nan
    zeros21 = [nan] * 21

    def state() -> Any:
        return b.ap.model.state

    def quat() -> tuple[float, float, float, float]:
        return _quaternion(0.0, 0.0, state().yaw)

    def attitude_quaternion() -> Any:
        return M.MAVLink_attitude_quaternion_message(b._boot_ms(), *quat(), 0.0, 0.0, 0.0,
                                                    [0.0] * 4)

    def highres_imu() -> Any:
        return M.MAVLink_highres_imu_message(b._boot_us(), 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2,
                                             0.0, 0.4, 955.0, 0.0, state().up, 25.0, 0x1FFF, 0)

    def odometry() -> Any:
        s = state()
        return M.MAVLink_odometry_message(b._boot_us(), 1, 8, s.n, s.e, -s.up, list(quat()),
                                          s.vn, s.ve, -s.vu, 0.0, 0.0, 0.0, zeros21, zeros21,
                                          0, 0, 100)

    def timesync() -> Any:
        return M.MAVLink_timesync_message(0, time.monotonic_ns())

    def servo_output_raw() -> Any:
        pwm = 1500 if b.ap.armed else 900
        return M.MAVLink_servo_output_raw_message(b._boot_us() & 0xFFFFFFFF, 0,
                                                  *([pwm] * 4), *([0] * 12))

    def attitude_target() -> Any:
        return M.MAVLink_attitude_target_message(b._boot_ms(), 0, list(quat()), 0.0, 0.0, 0.0,
                                                 0.5 if b.ap.armed else 0.0)

    def position_target_local_ned() -> Any:
        s = state()
        return M.MAVLink_position_target_local_ned_message(
            b._boot_ms(), 1, 0, s.n, s.e, -s.up, s.vn, s.ve, -s.vu, 0.0, 0.0, 0.0, s.yaw, 0.0)

    def distance_sensor() -> Any:
        up_cm = int(max(0.0, min(state().up - b.ap.home.up, 100.0)) * 100)
        return M.MAVLink_distance_sensor_message(b._boot_ms(), 10, 10000, up_cm, 0, 0, 25, 0)

    def mission_current() -> Any:
        return M.MAVLink_mission_current_message(0, len(b.ap.missions.mission.items), 0, 0)

    def system_time() -> Any:
        return M.MAVLink_system_time_message(int(time.time() * 1e6), b._boot_ms())

    def estimator_status() -> Any:
        return M.MAVLink_estimator_status_message(b._boot_us(), 0x33F, 0.1, 0.1, 0.1, 0.1, 0.0,
                                                  0.0, 0.5, 0.8)

    def gnss_integrity() -> Any:
        return D.MAVLink_gnss_integrity_message(0, 0, 1, 1, 1, 0, 0, 0, 255, 255, 255, 255)

    def open_drone_id_location() -> Any:
        lat, lon, alt = b.ap.global_position()
        s = state()
        return M.MAVLink_open_drone_id_location_message(
            0, 0, [0] * 20, 2 if b.ap.armed else 1, int(math.degrees(s.yaw)) % 360, 0, 0,
            _i32(lat * 1e7), _i32(lon * 1e7), alt, alt, 0, b.ap.alt_above_home_m(), 10, 4, 3,
            4, 0.0, 0)

    def open_drone_id_system() -> Any:
        return M.MAVLink_open_drone_id_system_message(0, 0, [0] * 20, 0, 0, 0, 0, 1, 0, -1000,
                                                      -1000, 0, 0, -1000, 0)

    def ping() -> Any:
        return M.MAVLink_ping_message(b._boot_us(), 0, 0, 0)

    def scaled_pressure() -> Any:
        return M.MAVLink_scaled_pressure_message(b._boot_ms(), 955.0, 0.0, 2500, 0)

    def current_mode() -> Any:
        return D.MAVLink_current_mode_message(0, b.ap.mode.custom_mode, b.ap.mode.custom_mode)

    def vibration() -> Any:
        return M.MAVLink_vibration_message(b._boot_us(), 0.01, 0.01, 0.01, 0, 0, 0)

    return {
        M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: estimator_status,
        MSG_ID_GNSS_INTEGRITY: gnss_integrity,
        M.MAVLINK_MSG_ID_OPEN_DRONE_ID_LOCATION: open_drone_id_location,
        M.MAVLINK_MSG_ID_OPEN_DRONE_ID_SYSTEM: open_drone_id_system,
        M.MAVLINK_MSG_ID_PING: ping,
        M.MAVLINK_MSG_ID_SCALED_PRESSURE: scaled_pressure,
        MSG_ID_CURRENT_MODE: current_mode,
        M.MAVLINK_MSG_ID_VIBRATION: vibration,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
        M.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
        M.MAVLINK_MSG_ID_ODOMETRY: odometry,
        M.MAVLINK_MSG_ID_TIMESYNC: timesync,
        M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
        M.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
        M.MAVLINK_MSG_ID_DISTANCE_SENSOR: distance_sensor,
        M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
        M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    }
