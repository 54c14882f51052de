"""A Snapshot's fields as keyword arguments, for the helpers that build one with changes:
`def snapshot(**changes: Unpack[SnapshotChanges]) -> Snapshot` checks every name and type."""

from __future__ import annotations

from typing import TypedDict

from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, VtolState


class SnapshotChanges(TypedDict, total=False):
    time_s: float
    connected: bool
    position: GeoPoint | None
    alt_rel_m: float | None
    home: GeoPoint | None
    velocity_ned_m_s: tuple[float, float, float] | None
    flight_mode: FlightMode
    armed: bool
    in_air: bool
    landed_state: LandedState
    vtol_state: VtolState
    battery_percent: float | None
    battery_voltage_v: float | None
    gps_fix_type: int
    satellites: int
    hdop: float | None
    heartbeat_age_s: float | None
    link_loss_percent: float | None
