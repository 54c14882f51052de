"""One moment of vehicle state, as plain data.

The adapter (`vehicle.py`) turns MAVSDK telemetry into these; everything downstream (monitor,
dashboard, fallback, checklist, recorder) reads only snapshots, so it can be tested without a
vehicle and never depends on MAVSDK types.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from rtlctl.base.plaindata import quick_init


class FlightMode(StrEnum):
    """PX4 flight modes as rtlctl names them (decoded from HEARTBEAT custom_mode)."""

    UNKNOWN = "UNKNOWN"
    MANUAL = "MANUAL"
    ALTCTL = "ALTCTL"
    POSCTL = "POSCTL"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    MISSION = "MISSION"
    RETURN = "RETURN"
    LAND = "LAND"
    OFFBOARD = "OFFBOARD"
    OTHER = "OTHER"


class LandedState(StrEnum):
    UNKNOWN = "UNKNOWN"
    ON_GROUND = "ON_GROUND"
    IN_AIR = "IN_AIR"
    TAKING_OFF = "TAKING_OFF"
    LANDING = "LANDING"


class VtolState(StrEnum):
    UNDEFINED = "UNDEFINED"
    TRANSITION_TO_FW = "TRANSITION_TO_FW"
    TRANSITION_TO_MC = "TRANSITION_TO_MC"
    MC = "MC"
    FW = "FW"


_GPS_FIX_NAMES = {
    0: "no GPS",
    1: "no fix",
    2: "2D fix",
    3: "3D fix",
    4: "DGPS",
    5: "RTK float",
    6: "RTK fixed",
}


def fix_name(fix_type: int) -> str:
    """MAVLink GPS_FIX_TYPE → the words a crew reads: the same in status, dashboard, checklist."""
    return _GPS_FIX_NAMES.get(fix_type, f"fix type {fix_type}")


def gps_text(snap: Snapshot) -> str:
    """The fix and satellites, as the dashboard and a refusal name them."""
    return f"{fix_name(snap.gps_fix_type)} · {snap.satellites} sats"


@dataclass(frozen=True)
class GeoPoint:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@quick_init
@dataclass(frozen=True)
class Snapshot:
    """Latest known state. `time_s` is the ground station's monotonic clock."""

    time_s: float
    connected: bool
    position: GeoPoint | None  # None until a global position is known
    alt_rel_m: float | None  # above home
    home: GeoPoint | None
    velocity_ned_m_s: tuple[float, float, float] | None
    flight_mode: FlightMode
    armed: bool
    in_air: bool
    landed_state: LandedState
    vtol_state: VtolState
    battery_percent: float | None  # 0..100
    battery_voltage_v: float | None
    gps_fix_type: (
        int  # MAVLink GPS_FIX_TYPE: 0/1 none, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed
    )
    satellites: int
    hdop: float | None
    heartbeat_age_s: float | None  # None: no heartbeat yet
    link_loss_percent: float | None

    @property
    def on_ground(self) -> bool:
        """On the ground by PX4's landed state (EXTENDED_SYS_STATE); while that is unknown, by
        the in-air flag. One definition, so the pre-checks, the fallback and the monitor agree."""
        if self.landed_state is LandedState.UNKNOWN:
            return not self.in_air
        return self.landed_state is LandedState.ON_GROUND
