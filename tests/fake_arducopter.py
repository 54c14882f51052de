"""A pymavlink ArduCopter 4.6.3 stand-in for the parameter traps (ardupilot-reference.md).

Why a fake beside `rtlctl sim --autopilot ardupilot`: the traps need a vehicle that misbehaves
on purpose in ways the real one was measured to — C-cast integers of every width, the PARAM_SET
type field ignored, INT16/INT8 saturating, no range checks, no reply for unknown names or NaN —
plus two lies: an echo that reports the requested value while another is stored (what MAVSDK
calls SUCCESS), and an echo of the wrong type while the value did change (MAVSDK's WRONG_TYPE).
Every PARAM_SET's raw float is recorded, so a test can prove no bytewise integer was ever sent.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from tests.fake_px4 import FakePx4

ARDUCOPTER_4_6_3 = 0x040603FF
INT8, INT16, INT32, REAL32 = 2, 4, 6, 9
_BITS = {INT8: 8, INT16: 16, INT32: 32}

DEFAULT_PARAMS: dict[str, tuple[float, int]] = {
    "RTL_ALT": (1500, INT32),
    "RTL_ALT_FINAL": (0, INT16),
    "RTL_CLIMB_MIN": (0, INT16),
    "RTL_CONE_SLOPE": (3.0, REAL32),
    "RTL_LOIT_TIME": (5000, INT32),
    "RTL_SPEED": (0, INT16),
    "RTL_ALT_TYPE": (0, INT8),
    "SYSID_THISMAV": (1, INT8),
    "WPNAV_SPEED": (1000, INT32),
}


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


class FakeArduCopter(FakePx4):
    def __init__(self, gcs_port: int, **kwargs: Any) -> None:
        super().__init__(gcs_port, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                         flight_sw_version=ARDUCOPTER_4_6_3, params={}, custom_mode=5,
                         **kwargs)
        self.ap_params: dict[str, tuple[float, int]] = dict(DEFAULT_PARAMS)
        self.raw_sets: list[tuple[str, float, int]] = []  # (name, raw float, sent type)
        self.store_instead: dict[str, float] = {}  # echo the request, store this
        self.wrong_type_echo: set[str] = set()  # echo as REAL32 (the value does change)

    def value(self, name: str) -> float:
        return self.ap_params[name][0]

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in sorted(self.ap_params):
                self._send_ap(name)
        elif kind == "PARAM_REQUEST_READ":
            names = sorted(self.ap_params)
            name = msg.param_id
            if 0 <= msg.param_index < len(names):
                name = names[msg.param_index]
            if name in self.ap_params:
                self._send_ap(name)
        elif kind == "PARAM_SET":
            self._set(msg)
        else:
            super()._handle(msg)

    def _set(self, msg: Any) -> None:
        name = msg.param_id
        raw = float(msg.param_value)
        self.raw_sets.append((name, raw, int(msg.param_type)))
        self.param_sets.append(name)
        if name not in self.ap_params or math.isnan(raw):
            return  # ArduPilot: no reply
        _, ptype = self.ap_params[name]  # its own type wins; the sent one is ignored
        if ptype in _BITS:
            bits = _BITS[ptype]
            low, high = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
            stored: float = max(low, min(high, int(raw)))  # C-cast, saturating
        else:
            stored = f32(raw)
        if name in self.store_instead:
            self.ap_params[name] = (self.store_instead[name], ptype)
            self._send_ap(name, shown=stored)  # "SUCCESS": echoes what was asked
            return
        self.ap_params[name] = (stored, ptype)
        self._send_ap(name, wrong_type=name in self.wrong_type_echo)

    def _send_version(self) -> None:
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        self._conn.mav.autopilot_version_send(
            caps, self.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)

    def _send_ap(self, name: str, shown: float | None = None, wrong_type: bool = False) -> None:
        value, ptype = self.ap_params[name]
        names = sorted(self.ap_params)
        self._conn.mav.param_value_send(
            name.encode(), float(value if shown is None else shown),
            REAL32 if wrong_type else ptype, len(names), names.index(name))


@contextmanager
def fake_arducopter(gcs_port: int, **kwargs: Any) -> Iterator[FakeArduCopter]:
    fake = FakeArduCopter(gcs_port, **kwargs)
    fake.start()
    try:
        yield fake
    finally:
        fake.stop()
