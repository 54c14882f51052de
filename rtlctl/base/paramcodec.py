"""A parameter's type and how its value travels in PARAM_SET / PARAM_VALUE's float field.

MAVLink carries every parameter value in one float32 field. PX4 puts an INT32's four bytes there
as they are ("bytewise", px4-reference.md §3), so INT32 1 travels as the float 1.4e-45; other
autopilots convert the integer to a float ("C cast": 1 travels as 1.0). Sending an INT32 the
wrong way writes a different number, so the encoding is chosen by the autopilot's family, once
(rtlctl.core.autopilots' `Autopilot.param_encoding`). Each encoding is an `encode(value, type)`
/ `decode(raw, type)` pair.

Plain data and pure functions: the simulator, the vehicle adapter and the parameter workflows
all share this one definition (the simulator to speak PX4's encoding, the others to read it).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


class ParamType(StrEnum):
    """The two PX4 parameter types; PX4 ignores a write of the wrong one."""

    FLOAT = "FLOAT"
    INT32 = "INT32"

    @property
    def mav_type(self) -> int:
        return MAV_PARAM_TYPE_INT32 if self is ParamType.INT32 else MAV_PARAM_TYPE_REAL32

    @classmethod
    def from_mav_type(cls, mav_type: int) -> ParamType | None:
        """None for the types PX4 never uses (INT8, UINT16, REAL64, ...)."""
        return {MAV_PARAM_TYPE_INT32: cls.INT32, MAV_PARAM_TYPE_REAL32: cls.FLOAT}.get(mav_type)


def to_float32(x: float) -> float:
    """The value a vehicle stores: parameters are float32 on the wire and on board."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def float32_text(x: float) -> str:
    """The shortest decimal that reads back as the same float32 ("0.1", not
    "0.10000000149011612"); integers print without ".0", which every profile format reads."""
    if not math.isfinite(x):
        return repr(x)
    f = to_float32(x)
    text = repr(f)
    for digits in range(1, 10):
        candidate = repr(float(f"{f:.{digits}g}"))  # "30.0", not "3e+01"
        try:
            if to_float32(float(candidate)) == f:
                text = candidate[:-2] if candidate.endswith(".0") else candidate
                break
        except OverflowError:  # rounds past the float32 maximum at this precision
            continue
    return text


def shortest_float32(x: float) -> float:
    """`x` as the float32 it is stored as, written with the fewest digits (see float32_text)."""
    return float(float32_text(x)) if math.isfinite(x) else x


class ParamEncoding(Protocol):
    """How one autopilot puts a typed value into the float field, and takes it out again."""

    @property
    def name(self) -> str: ...

    def encode(self, value: float, ptype: ParamType) -> float: ...

    def decode(self, raw: float, ptype: ParamType) -> float: ...


@dataclass(frozen=True)
class Bytewise:
    """PX4: an INT32's bytes are the float's bytes. Some INT32s (negative ones, for one) become
    a NaN or infinite float on the wire; `encode` returns it as it is, callers that cannot carry
    it (JSON) check `math.isfinite`."""

    name: str = "bytewise"

    def encode(self, value: float, ptype: ParamType) -> float:
        if ptype is ParamType.INT32:
            return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
        return to_float32(float(value))

    def decode(self, raw: float, ptype: ParamType) -> float:
        """INT32 → the integer (as a float with an integral value); FLOAT → its float32."""
        if ptype is ParamType.INT32:
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return to_float32(raw) if math.isfinite(raw) else raw


@dataclass(frozen=True)
class CCast:
    """Autopilots other than PX4: an INT32 travels as the float of its value."""

    name: str = "c-cast"

    def encode(self, value: float, ptype: ParamType) -> float:
        if ptype is ParamType.INT32:
            return float(int(value))
        return to_float32(float(value))

    def decode(self, raw: float, ptype: ParamType) -> float:
        if ptype is ParamType.INT32:
            return float(int(raw)) if math.isfinite(raw) else raw
        return to_float32(raw) if math.isfinite(raw) else raw


PX4_BYTEWISE = Bytewise()
C_CAST = CCast()


ENCODINGS: dict[str, ParamEncoding] = {e.name: e for e in (PX4_BYTEWISE, C_CAST)}


def encoding_named(name: str) -> ParamEncoding:
    """The encoding an autopilot family chooses, by its name ("bytewise", "c-cast"): the family
    (rtlctl.core.autopilots) says which, this module only knows how each one works."""
    return ENCODINGS[name]
