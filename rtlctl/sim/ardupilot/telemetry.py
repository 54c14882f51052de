"""What ArduCopter 4.6.3 sends, and when: its HEARTBEAT and AUTOPILOT_VERSION, and streams that
stay at 0 until a ground station asks (SET_MESSAGE_INTERVAL, or REQUEST_DATA_STREAM by group).

Over SITL's serial1 (SR1_* all 0) only the 1 Hz HEARTBEAT, STATUSTEXT and what is requested
(AUTOPILOT_VERSION, HOME_POSITION, PARAM_VALUE) arrive; MAVSDK 4 leaves telemetry rates at 0
unless its set_rate_* calls are made (ardupilot-reference.md).
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from rtlctl.sim.ardupilot.autopilot import ArduCopterAutopilot
from rtlctl.sim.ardupilot.modes import CopterMode
from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.params import ParamStore
from rtlctl.sim.telemetry import DEFAULT_RATES_HZ, MessageBuilder, StreamSchedule

M = mavlink

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_TERRAIN
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)

# Everything silent at boot but the heartbeat (SR1_* = 0).
ARDUPILOT_RATES_HZ: dict[int, float] = {
    mid: (1.0 if mid == M.MAVLINK_MSG_ID_HEARTBEAT else 0.0) for mid in DEFAULT_RATES_HZ
}

# MAV_DATA_STREAM groups → the messages of ours they carry (GCS_MAVLINK stream tables).
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
    ),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_RC_CHANNELS,),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (
        M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_HOME_POSITION,
    ),
}


class ArduStreamSchedule(StreamSchedule):
    defaults = ARDUPILOT_RATES_HZ

    def request_data_stream(self, stream_id: int, rate_hz: float, start: bool, now: float) -> None:
        """REQUEST_DATA_STREAM: a whole group at `rate_hz` (0 or start_stop 0 stops it)."""
        groups = DATA_STREAMS.values() if stream_id == M.MAV_DATA_STREAM_ALL else [
            DATA_STREAMS.get(stream_id, ())
        ]
        hz = min(max(rate_hz, 0.0), 50.0) if start else 0.0
        for group in groups:
            for mid in group:
                self.rates[mid] = hz
                self.next_due[mid] = now


class ArduMessageBuilder(MessageBuilder):
    def __init__(self, ap: Autopilot, params: ParamStore) -> None:
        super().__init__(ap, params)
        assert isinstance(ap, ArduCopterAutopilot)
        self.copter = ap

    def heartbeat(self) -> Any:
        ap = self.copter
        cm = ap.copter_mode
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if cm in (CopterMode.GUIDED, CopterMode.AUTO, CopterMode.RTL):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if cm.is_auto:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if ap.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.failsafe is not None:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if ap.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(cm), status, 3
        )

    def autopilot_version(self) -> Any:
        ap = self.copter
        git_hash = list(b"a1f4b9c2")  # flight_custom_version: the first bytes of the git hash
        uid = 0x0A9D000000000000 + ap.cfg.sysid
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, ap.cfg.flight_sw_version, 0, 0, 0, git_hash, [0] * 8, [0] * 8,
            0x1209, 0x5740, uid, [0] * 18,
        )
