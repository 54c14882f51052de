"""The parameter wire codec: each encoding round-trips every value of its type, and PX4's is the
bytewise one (INT32 1 travels as the float whose bits are 0x00000001)."""

from __future__ import annotations

import math
import struct

from hypothesis import given
from hypothesis import strategies as st

from rtlctl.base.paramcodec import (
    C_CAST,
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    PX4_BYTEWISE,
    ParamType,
    encoding_named,
    float32_text,
    shortest_float32,
    to_float32,
)
from rtlctl.core.autopilots import ARDUPILOT, PX4, param_encoding_for

INT32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
FLOAT32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def test_px4_is_bytewise_and_others_cast() -> None:
    assert PX4.param_encoding is PX4_BYTEWISE is encoding_named("bytewise")
    assert ARDUPILOT.param_encoding is C_CAST is encoding_named("c-cast")
    assert param_encoding_for("PX4") is PX4_BYTEWISE
    assert param_encoding_for("ArduPilot") is C_CAST
    assert param_encoding_for("other") is C_CAST  # MAVLink's own for an unknown autopilot
    assert PX4_BYTEWISE.encode(1, ParamType.INT32) == struct.unpack("<f", b"\x01\0\0\0")[0]
    assert C_CAST.encode(1, ParamType.INT32) == 1.0
    assert math.isnan(PX4_BYTEWISE.encode(-1, ParamType.INT32))  # 0xFFFFFFFF is a NaN


def test_mav_types() -> None:
    assert ParamType.INT32.mav_type == MAV_PARAM_TYPE_INT32 == 6
    assert ParamType.FLOAT.mav_type == MAV_PARAM_TYPE_REAL32 == 9
    assert ParamType.from_mav_type(6) is ParamType.INT32
    assert ParamType.from_mav_type(9) is ParamType.FLOAT
    assert ParamType.from_mav_type(2) is None


@given(INT32)
def test_bytewise_int32_round_trips_through_the_float_bits(value: int) -> None:
    raw = PX4_BYTEWISE.encode(value, ParamType.INT32)
    assert struct.pack("<f", raw) == struct.pack("<i", value) or math.isnan(raw)
    if not math.isnan(raw):  # a NaN's payload is not guaranteed to survive a float round trip
        assert PX4_BYTEWISE.decode(raw, ParamType.INT32) == value


@given(st.integers(min_value=-(2**24), max_value=2**24))
def test_c_cast_int32_round_trips_where_a_float32_is_exact(value: int) -> None:
    raw = C_CAST.encode(value, ParamType.INT32)
    assert raw == float(value)
    assert C_CAST.decode(raw, ParamType.INT32) == value


@given(FLOAT32)
def test_floats_travel_as_their_float32_in_both_encodings(x: float) -> None:
    for enc in (PX4_BYTEWISE, C_CAST):
        raw = enc.encode(x, ParamType.FLOAT)
        assert raw == to_float32(x)
        assert enc.decode(raw, ParamType.FLOAT) == to_float32(x)


@given(FLOAT32)
def test_shortest_text_is_the_same_float32(x: float) -> None:
    assert to_float32(float(float32_text(x))) == to_float32(x)
    assert to_float32(shortest_float32(x)) == to_float32(x)
    assert float32_text(0.1) == "0.1" and float32_text(30.0) == "30"
