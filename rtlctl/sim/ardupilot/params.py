"""ArduCopter 4.6.3's parameter table and store, as its MAVLink parameter protocol behaves.

Measured on the SITL (ardupilot-reference.md) and in GCS_Param.cpp / AP_Param::set_float:
values travel C-cast in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), the
PARAM_SET type field is ignored (the parameter's own type wins), integers get 0.01 added away
from zero and are truncated, INT16/INT8 saturate, nothing is range-checked, an unknown name or a
NaN/inf value gets no reply, and an INT32 at or above 2^31 makes the float→int conversion trap:
the SITL died with a floating-point exception (the store reports CRASHED; the simulator stops).

The flight model and the shared autopilot code read PX4 names (MPC_XY_CRUISE, …); `get()` and
`as_mapping()` answer those from ArduPilot's own values (WPNAV_SPEED/100, …), so ArduCopter's
speeds drive the same model. Those aliases are never visible on the link.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from enum import IntEnum

from rtlctl.base.paramcodec import ParamType, to_float32
from rtlctl.sim.params import ParamStore, SetOutcome


class ApType(IntEnum):
    """MAV_PARAM_TYPE as ArduPilot reports each AP_Param type."""

    INT8 = 2
    INT16 = 4
    INT32 = 6
    FLOAT = 9

    @property
    def is_int(self) -> bool:
        return self is not ApType.FLOAT

    @property
    def bounds(self) -> tuple[float, float]:
        return {
            ApType.INT8: (-128.0, 127.0),
            ApType.INT16: (-32768.0, 32767.0),
            ApType.INT32: (-2147483648.0, 2147483647.0),
            ApType.FLOAT: (-math.inf, math.inf),
        }[self]


I8, I16, I32, F = ApType.INT8, ApType.INT16, ApType.INT32, ApType.FLOAT


@dataclass(frozen=True)
class ApParam:
    name: str
    ptype: ApType
    default: float


def _table() -> tuple[ApParam, ...]:
    rows: list[tuple[str, ApType, float]] = [
        # Return (ArduCopter/Parameters.cpp; ardupilot-reference.md)
        ("RTL_ALT", I32, 1500), ("RTL_ALT_FINAL", I16, 0), ("RTL_ALT_TYPE", I8, 0),
        ("RTL_CLIMB_MIN", I16, 0), ("RTL_CONE_SLOPE", F, 3.0), ("RTL_LOIT_TIME", I32, 5000),
        ("RTL_OPTIONS", I32, 0), ("RTL_SPEED", I16, 0),
        # Waypoint navigation (libraries/AC_WPNav)
        ("WPNAV_SPEED", F, 1000), ("WPNAV_SPEED_UP", F, 250), ("WPNAV_SPEED_DN", F, 150),
        ("WPNAV_RADIUS", F, 200), ("WPNAV_ACCEL", F, 250), ("WPNAV_ACCEL_Z", F, 100),
        ("WPNAV_ACCEL_C", F, 0), ("WPNAV_JERK", F, 1), ("WPNAV_RFND_USE", I8, 1),
        ("WPNAV_TER_MARGIN", F, 10),
        ("LOIT_SPEED", F, 1250), ("LOIT_ACC_MAX", F, 500), ("LOIT_ANG_MAX", F, 0),
        ("LOIT_BRK_ACCEL", F, 250), ("LOIT_BRK_DELAY", F, 1), ("LOIT_BRK_JERK", F, 500),
        # Landing
        ("LAND_SPEED", I16, 50), ("LAND_SPEED_HIGH", I16, 0), ("LAND_ALT_LOW", I16, 1000),
        ("LAND_REPOSITION", I8, 1), ("LAND_OPTIONS", I32, 0),
        # Pilot
        ("PILOT_SPEED_UP", I16, 250), ("PILOT_SPEED_DN", I16, 0), ("PILOT_ACCEL_Z", I16, 250),
        ("PILOT_TKOFF_ALT", F, 0), ("PILOT_THR_BHV", I16, 0), ("PILOT_Y_RATE", F, 202.5),
        ("GUID_TIMEOUT", F, 3), ("GUID_OPTIONS", I32, 0), ("TKOFF_SLEW_TIME", F, 2),
        # Fence, failsafes, battery
        ("FENCE_ENABLE", I8, 0), ("FENCE_TYPE", I8, 7), ("FENCE_ACTION", I8, 1),
        ("FENCE_ALT_MAX", F, 100), ("FENCE_ALT_MIN", F, -10), ("FENCE_RADIUS", F, 300),
        ("FENCE_MARGIN", F, 2), ("FENCE_TOTAL", I8, 0),
        ("FS_THR_ENABLE", I8, 1), ("FS_THR_VALUE", I16, 975), ("FS_GCS_ENABLE", I8, 0),
        ("FS_GCS_TIMEOUT", F, 5), ("FS_OPTIONS", I32, 0), ("FS_EKF_ACTION", I8, 1),
        ("FS_EKF_THRESH", F, 0.8), ("FS_CRASH_CHECK", I8, 1),
        ("BATT_MONITOR", I8, 4), ("BATT_CAPACITY", I32, 3300), ("BATT_LOW_VOLT", F, 10.5),
        ("BATT_CRT_VOLT", F, 0), ("BATT_LOW_MAH", F, 0), ("BATT_CRT_MAH", F, 0),
        ("BATT_FS_LOW_ACT", I8, 0), ("BATT_FS_CRT_ACT", I8, 0), ("BATT_ARM_VOLT", F, 0),
        # Rally points (libraries/AP_Rally)
        ("RALLY_TOTAL", I8, 0), ("RALLY_LIMIT_KM", F, 0.3), ("RALLY_INCL_HOME", I8, 1),
        # Modes, arming, system
        ("FLTMODE_CH", I8, 5), ("FLTMODE1", I8, 7), ("FLTMODE2", I8, 9), ("FLTMODE3", I8, 6),
        ("FLTMODE4", I8, 3), ("FLTMODE5", I8, 5), ("FLTMODE6", I8, 0),
        ("ARMING_CHECK", I32, 1), ("ARMING_RUDDER", I8, 2), ("ARMING_ACCTHRESH", F, 0.75),
        ("DISARM_DELAY", I8, 10), ("ANGLE_MAX", I16, 3000),
        ("SYSID_THISMAV", I16, 1), ("SYSID_MYGCS", I16, 255), ("FORMAT_VERSION", I16, 120),
        ("FRAME_CLASS", I8, 1), ("FRAME_TYPE", I8, 1), ("SCHED_LOOP_RATE", I16, 400),
        ("GPS_TYPE", I8, 1), ("GPS_AUTO_SWITCH", I8, 1), ("AHRS_EKF_TYPE", I8, 3),
        ("EK3_ENABLE", I8, 1), ("EK2_ENABLE", I8, 0), ("COMPASS_ENABLE", I8, 1),
        ("COMPASS_USE", I8, 1), ("TERRAIN_ENABLE", I8, 1), ("AVOID_ENABLE", I8, 3),
        ("LOG_BITMASK", I32, 176126), ("LOG_BACKEND_TYPE", I8, 1),
        ("INS_GYRO_FILTER", I16, 20), ("INS_ACCEL_FILTER", I16, 20),
        ("MOT_SPIN_ARM", F, 0.1), ("MOT_SPIN_MIN", F, 0.15), ("MOT_SPIN_MAX", F, 0.95),
        ("MOT_THST_HOVER", F, 0.35), ("MOT_PWM_TYPE", I8, 0),
        ("PSC_POSXY_P", F, 1.0), ("PSC_POSZ_P", F, 1.0), ("PSC_VELXY_P", F, 2.0),
        ("PSC_ACCZ_P", F, 0.5), ("ATC_ANG_RLL_P", F, 4.5), ("ATC_ANG_PIT_P", F, 4.5),
        ("ATC_ANG_YAW_P", F, 4.5), ("ATC_RAT_RLL_P", F, 0.135), ("ATC_RAT_PIT_P", F, 0.135),
        ("ATC_RAT_YAW_P", F, 0.18), ("ATC_ACCEL_R_MAX", F, 110000),
        ("ATC_ACCEL_P_MAX", F, 110000), ("ATC_ACCEL_Y_MAX", F, 27000),
        ("SERIAL0_BAUD", I32, 115), ("SERIAL0_PROTOCOL", I8, 2),
        ("SERIAL1_BAUD", I32, 57), ("SERIAL1_PROTOCOL", I8, 2),
        ("STAT_BOOTCNT", I16, 1), ("STAT_RUNTIME", I32, 0), ("STAT_FLTTIME", I32, 0),
    ]
    for stream in ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1",
                   "EXTRA2", "EXTRA3", "PARAMS", "ADSB"):
        rows.append((f"SR1_{stream}", I16, 0))  # serial1: nothing streams until asked
    for ch in range(1, 17):
        rows += [(f"RC{ch}_MIN", I16, 1100), (f"RC{ch}_MAX", I16, 1900),
                 (f"RC{ch}_TRIM", I16, 1500), (f"RC{ch}_REVERSED", I8, 0),
                 (f"RC{ch}_DZ", I16, 20 if ch <= 4 else 0), (f"RC{ch}_OPTION", I16, 0)]
        rows += [(f"SERVO{ch}_FUNCTION", I16, 33 + ch - 1 if ch <= 4 else 0),
                 (f"SERVO{ch}_MIN", I16, 1100), (f"SERVO{ch}_MAX", I16, 1900),
                 (f"SERVO{ch}_TRIM", I16, 1500), (f"SERVO{ch}_REVERSED", I8, 0)]
    return tuple(ApParam(n, t, float(v)) for n, t, v in rows)


AP_PARAMS: tuple[ApParam, ...] = _table()
AP_BY_NAME: dict[str, ApParam] = {p.name: p for p in AP_PARAMS}


def _f32(x: float) -> float:
    """The value as the float32 the MAVLink field (and ArduPilot's float maths) holds."""
    try:
        return to_float32(x)
    except OverflowError:
        return math.copysign(math.inf, x)


class Crash(Exception):
    """The write that made the SITL die (float → int32 conversion trap)."""


def c_cast(raw: float, ptype: ApType) -> float:
    """AP_Param::set_float for a PARAM_SET value: what the parameter ends up holding.

    Raises Crash for an INT32 whose clamped float32 is 2^31 or more (2147483647.0 is 2^31 in
    float32: the conversion overflows and the SITL trapped with SIGFPE)."""
    v = _f32(raw)
    if not ptype.is_int:
        return v
    v = _f32(v + (0.01 if v >= 0 else -0.01))
    low, high = ptype.bounds
    v = min(max(v, low), _f32(high))
    if ptype is ApType.INT32 and v >= 2.0**31:
        raise Crash(f"float {v:.0f} does not fit an int32")
    return float(math.trunc(v))


# PX4 name → how ArduCopter's own values answer it (the flight model and shared code read these).
_Alias = Callable[[Mapping[str, float]], float]
_ALIASES: dict[str, _Alias] = {
    "MPC_XY_CRUISE": lambda v: v["WPNAV_SPEED"] / 100,
    "MPC_XY_VEL_MAX": lambda v: v["WPNAV_SPEED"] / 100,
    "MPC_ACC_HOR": lambda v: v["WPNAV_ACCEL"] / 100,
    "MPC_ACC_UP_MAX": lambda v: v["WPNAV_ACCEL_Z"] / 100,
    "MPC_Z_VEL_MAX_UP": lambda v: v["WPNAV_SPEED_UP"] / 100,
    "MPC_Z_VEL_MAX_DN": lambda v: v["WPNAV_SPEED_DN"] / 100,
    "MPC_Z_V_AUTO_UP": lambda v: v["WPNAV_SPEED_UP"] / 100,
    "MPC_Z_V_AUTO_DN": lambda v: v["WPNAV_SPEED_DN"] / 100,
    "MPC_TKO_SPEED": lambda v: v["WPNAV_SPEED_UP"] / 100,
    "MPC_LAND_SPEED": lambda v: v["LAND_SPEED"] / 100,
    "MPC_LAND_ALT1": lambda v: v["LAND_ALT_LOW"] / 100,
    "MPC_LAND_ALT2": lambda v: v["LAND_ALT_LOW"] / 100,
    "NAV_ACC_RAD": lambda v: v["WPNAV_RADIUS"] / 100,
    "NAV_LOITER_RAD": lambda v: 80.0,
    "COM_RC_OVERRIDE": lambda v: 0.0,
    "COM_DISARM_LAND": lambda v: 1.0,  # the land detector's second, then disarm (LAND, RTL)
    "COM_LOW_BAT_ACT": lambda v: 0.0,
    "BAT_LOW_THR": lambda v: 0.15,
    "BAT_CRIT_THR": lambda v: 0.07,
    "BAT_EMERGEN_THR": lambda v: 0.05,
    "MIS_TAKEOFF_ALT": lambda v: 2.5,
    "FW_AIRSPD_TRIM": lambda v: 15.0,
    "FW_R_LIM": lambda v: 50.0,
    "FW_T_CLMB_MAX": lambda v: 5.0,
    "FW_T_SINK_MAX": lambda v: 5.0,
    "VT_F_TRANS_DUR": lambda v: 5.0,
    "VT_B_TRANS_DUR": lambda v: 4.0,
}


class _AliasView(Mapping[str, float]):
    """ArduPilot's values, plus the PX4 names the shared code reads, computed live."""

    def __init__(self, values: dict[str, float]) -> None:
        self._values = values

    def __getitem__(self, name: str) -> float:
        if name in self._values:
            return self._values[name]
        alias = _ALIASES.get(name)
        if alias is None:
            raise KeyError(name)
        return float(alias(self._values))

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)


class ArduParamStore(ParamStore):
    """ArduCopter's parameters by name (in name order), with its write rules and fault hooks."""

    def __init__(self, sysid: int = 1) -> None:  # no super().__init__: another table entirely
        self._names = sorted(AP_BY_NAME)
        self._index = {n: i for i, n in enumerate(self._names)}
        self._values = {p.name: p.default for p in AP_PARAMS}
        self._values["SYSID_THISMAV"] = float(sysid)
        self._view = _AliasView(self._values)
        self._path = None
        self._refuse_next = None
        self._lie_next: tuple[str, float | None] | None = None  # (name or "", stored value)
        self.save_error = None
        self.crash_reason: str | None = None

    # -- reading ---------------------------------------------------------------------------
    def get(self, name: str) -> float:
        return self._view[name]

    def ap_type(self, name: str) -> ApType:
        return AP_BY_NAME[name].ptype

    def ptype(self, name: str) -> ParamType:
        return ParamType.INT32 if self.ap_type(name).is_int else ParamType.FLOAT

    def as_mapping(self) -> Mapping[str, float]:
        return self._view

    def format(self, name: str) -> str:
        value = self._values[name]
        return str(int(value)) if self.ap_type(name).is_int else repr(float(value))

    def wire_value(self, name: str, value: float | None = None) -> tuple[float, int]:
        """C-cast: the value itself in the float field, typed with the parameter's own type."""
        v = self._values[name] if value is None else value
        return _f32(v), int(self.ap_type(name))

    def shown(self, name: str, raw: float, mav_type: int) -> str:
        return repr(raw) if not math.isfinite(raw) or not self.ap_type(name).is_int else (
            f"{raw:g}"
        )

    # -- writing ---------------------------------------------------------------------------
    def lie_next(self, name: str | None, stored: float | None) -> None:
        """The next PARAM_SET (of `name`, or any) echoes the value asked for, as if stored,
        while the vehicle keeps `stored` (None: its old value)."""
        self._lie_next = (name or "", stored)

    def set_from_mavlink(self, name: str, raw: float, mav_type: int) -> tuple[SetOutcome, float]:
        """Apply a PARAM_SET; returns the outcome and the value to echo."""
        if name not in self._values:
            return SetOutcome.UNKNOWN, math.nan
        if not math.isfinite(raw):
            return SetOutcome.DROPPED, math.nan
        ptype = self.ap_type(name)  # mav_type ignored: the parameter's own type wins
        try:
            value = c_cast(raw, ptype)
        except Crash as exc:
            self.crash_reason = f"floating-point exception setting {name} to {raw:.0f}: {exc}"
            return SetOutcome.CRASHED, math.nan
        if self._refuse_next is not None and self._refuse_next in ("", name):
            self._refuse_next = None
            return SetOutcome.REFUSED, self._values[name]
        if self._lie_next is not None and self._lie_next[0] in ("", name):
            _who, stored = self._lie_next
            self._lie_next = None
            if stored is not None:
                self._values[name] = c_cast(stored, ptype)
            return SetOutcome.LIED, value
        self._values[name] = value
        return SetOutcome.STORED, value

    def set(self, name: str, value: float) -> None:
        ptype = self.ap_type(name)
        if ptype.is_int:
            low, high = ptype.bounds
            self._values[name] = float(math.trunc(min(max(value, low), high)))
        else:
            self._values[name] = _f32(value)
