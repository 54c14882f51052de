"""The vehicle adapter: the only package that imports mavsdk.

Use `async with connect(url, timeout_s) as vehicle:` (several vehicles on one link:
`async with connect_fleet(url, timeout_s, selection) as fleet:`); everything it returns is plain
rtlctl data (Snapshot, VehicleInfo, ParamValue) and every failure an rtlctl.base.errors class.

The names are loaded on first use (PEP 562): importing a light submodule (`urls`, `_threads`)
must not load MAVSDK, or `rtlctl --help` pays for it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rtlctl.base.paramcodec import ParamType
    from rtlctl.vehicle.connection import Vehicle, VehicleInfo
    from rtlctl.vehicle.fleet import DuplicateSourceError, Fleet
    from rtlctl.vehicle.opening import connect, connect_fleet
    from rtlctl.vehicle.params import ParamValue, UnknownParamError
    from rtlctl.vehicle.urls import ACCEPTED_FORMS, validate_connection_url

_WHERE = {
    "Vehicle": "connection",
    "VehicleInfo": "connection",
    "connect": "opening",
    "Fleet": "fleet",
    "connect_fleet": "opening",
    "DuplicateSourceError": "fleet",
    "ParamType": "rtlctl.base.paramcodec",
    "ParamValue": "params",
    "UnknownParamError": "params",
    "ACCEPTED_FORMS": "urls",
    "validate_connection_url": "urls",
}

__all__ = [
    "ACCEPTED_FORMS",
    "DuplicateSourceError",
    "Fleet",
    "ParamType",
    "ParamValue",
    "UnknownParamError",
    "Vehicle",
    "VehicleInfo",
    "connect",
    "connect_fleet",
    "validate_connection_url",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'rtlctl.vehicle' has no attribute {name!r}")
    full = module if module.startswith("rtlctl.") else f"rtlctl.vehicle.{module}"
    value = getattr(importlib.import_module(full), name)
    globals()[name] = value
    return value
