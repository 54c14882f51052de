"""The vehicle adapter: the only package that imports mavsdk.

Use `async with connect(url, timeout_s) as vehicle:`; everything it returns is plain rtlctl data
(Snapshot, VehicleInfo, ParamValue) and every failure an rtlctl.errors class.
"""

from __future__ import annotations

from rtlctl.paramcodec import ParamType
from rtlctl.vehicle.connection import Vehicle, VehicleInfo, connect
from rtlctl.vehicle.params import ParamValue, UnknownParamError
from rtlctl.vehicle.urls import ACCEPTED_FORMS, validate_connection_url

__all__ = [
    "ACCEPTED_FORMS",
    "ParamType",
    "ParamValue",
    "UnknownParamError",
    "Vehicle",
    "VehicleInfo",
    "connect",
    "validate_connection_url",
]
