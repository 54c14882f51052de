"""The simulated PX4's parameter table and store.

Boot values are what a PX4 1.16 SIH airframe of each vehicle type boots with (px4-reference.md
§8), not the metadata defaults, because that is what a user's first `rtlctl params` will see on a
real SITL. The store behaves as PX4 1.16 was measured to: ranges are not enforced, a write of the
wrong type is ignored, and INT32 values travel bytewise in the float field.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import loads_json, read_text_file
from rtlctl.base.outpaths import write_atomically
from rtlctl.base.paramcodec import PX4_BYTEWISE, ParamType


@dataclass(frozen=True)
class ParamSpec:
    name: str
    ptype: ParamType
    mc: float
    fw: float
    vtol: float

    def boot_value(self, vehicle: str) -> float:
        value = {"mc": self.mc, "fw": self.fw, "vtol": self.vtol}[vehicle]
        return float(int(value)) if self.ptype is ParamType.INT32 else float(value)


def _p(
    name: str, ptype: ParamType, mc: float, fw: float | None = None, vtol: float | None = None
) -> ParamSpec:
    return ParamSpec(name, ptype, mc, mc if fw is None else fw, mc if vtol is None else vtol)


F, INT = ParamType.FLOAT, ParamType.INT32

# name, type, quad (10040), plane (10041), standard VTOL (10043)
PARAM_SPECS: tuple[ParamSpec, ...] = (
    # Return (px4-reference.md §3, boot values §8)
    _p("RTL_RETURN_ALT", F, 30.0, 100.0, 60.0),
    _p("RTL_DESCEND_ALT", F, 10.0, 100.0, 30.0),
    _p("RTL_LAND_DELAY", F, 0.0, -1.0, 0.0),
    _p("RTL_MIN_DIST", F, 10.0),
    _p("RTL_CONE_ANG", INT, 45),
    _p("RTL_LOITER_RAD", F, 80.0),
    _p("RTL_TYPE", INT, 0, 1, 1),
    _p("RTL_TIME_FACTOR", F, 1.1),
    _p("RTL_TIME_MARGIN", INT, 100),  # seconds, an INT32 (PX4 main's PARAM_VALUE type 6)
    _p("RTL_APPR_FORCE", INT, 0),  # PX4 main only (px4-reference.md §10)
    _p("RTL_PLD_MD", INT, 0),  # PX4 main only
    _p("NAV_LOITER_RAD", F, 80.0),
    _p("NAV_ACC_RAD", F, 2.0, 10.0, 10.0),
    _p("NAV_MC_ALT_RAD", F, 0.8),
    _p("NAV_FW_ALT_RAD", F, 10.0),
    _p("NAV_DLL_ACT", INT, 0),
    _p("NAV_RCL_ACT", INT, 2),
    # Commander
    _p("COM_RC_OVERRIDE", INT, 1),
    _p("COM_OF_LOSS_T", F, 1.0),
    _p("COM_OBL_RC_ACT", INT, 0),
    _p("COM_DISARM_LAND", F, 2.0),
    _p("COM_DISARM_PRFLT", F, 10.0),
    _p("COM_DL_LOSS_T", F, 10.0),
    _p("COM_LOW_BAT_ACT", INT, 0),
    _p("COM_ARM_WO_GPS", INT, 1),
    _p("BAT_LOW_THR", F, 0.15),
    _p("BAT_CRIT_THR", F, 0.07),
    _p("BAT_EMERGEN_THR", F, 0.05),
    # Geofence (read by checks; the sim does not enforce it)
    _p("GF_ACTION", INT, 2),
    _p("GF_MAX_HOR_DIST", F, 0.0),
    _p("GF_MAX_VER_DIST", F, 0.0),
    # Mission / takeoff
    _p("MIS_TAKEOFF_ALT", F, 2.5, 40.0, 2.5),
    # Multicopter position control (flight model limits)
    _p("MPC_XY_CRUISE", F, 5.0),
    _p("MPC_XY_VEL_MAX", F, 12.0),
    _p("MPC_ACC_HOR", F, 3.0),
    _p("MPC_Z_VEL_MAX_UP", F, 3.0),
    _p("MPC_Z_VEL_MAX_DN", F, 1.5),
    _p("MPC_Z_V_AUTO_UP", F, 3.0),
    _p("MPC_Z_V_AUTO_DN", F, 1.5),
    _p("MPC_TKO_SPEED", F, 1.5),
    _p("MPC_LAND_SPEED", F, 0.7),
    _p("MPC_LAND_ALT1", F, 10.0),
    _p("MPC_LAND_ALT2", F, 5.0),
    # Fixed-wing (flight model limits)
    _p("FW_AIRSPD_TRIM", F, 15.0, 14.0, 10.0),
    _p("FW_AIRSPD_MIN", F, 10.0, 10.0, 7.0),
    _p("FW_AIRSPD_MAX", F, 20.0),
    _p("FW_T_CLMB_MAX", F, 5.0),
    _p("FW_T_SINK_MAX", F, 5.0),
    _p("FW_T_SINK_MIN", F, 2.0),
    _p("FW_R_LIM", F, 50.0),
    # VTOL
    _p("VT_F_TRANS_DUR", F, 5.0),
    _p("VT_B_TRANS_DUR", F, 4.0),
    _p("VT_TYPE", INT, 2),
    # System
    _p("MAV_SYS_ID", INT, 1),
    _p("MAV_TYPE", INT, 2, 1, 22),
    _p("SYS_AUTOSTART", INT, 10040, 10041, 10043),
    _p("SYS_HITL", INT, 0),
)

SPECS_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in PARAM_SPECS}
MAIN_ONLY = ("RTL_APPR_FORCE", "RTL_PLD_MD")  # parameters PX4 main has and 1.16 lacks


class SetOutcome(StrEnum):
    STORED = "stored"
    IGNORED = "ignored"  # wrong type: PX4 keeps the value and echoes it
    REFUSED = "refused"  # a fault hook told the store to drop this write
    UNKNOWN = "unknown"  # no such parameter: PX4 does not answer
    DROPPED = "dropped"  # NaN/inf: ArduPilot does not answer
    CRASHED = "crashed"  # ArduPilot SITL died on this write (INT32 ≥ 2^31)
    LIED = "lied"  # fault hook: echoes the value asked for while storing another


class ParamStore:
    """Values by name in PX4's order (sorted by name), optionally persisted to a JSON file."""

    def __init__(
        self, vehicle: str, sysid: int = 1, path: Path | None = None, px4_version: str = "1.16"
    ) -> None:
        names = sorted(SPECS_BY_NAME)
        old = px4_version == "1.11"
        if old:  # RTL_LOITER_RAD arrived in v1.12
            names.remove("RTL_LOITER_RAD")
        if px4_version == "1.18":  # PX4 main dropped COM_RC_OVERRIDE (px4-reference.md §10)
            names.remove("COM_RC_OVERRIDE")
        else:  # and added these
            names = [n for n in names if n not in MAIN_ONLY]
        self._names = names
        self._index = {n: i for i, n in enumerate(self._names)}
        self._values: dict[str, float] = {n: SPECS_BY_NAME[n].boot_value(vehicle) for n in names}
        self._values["MAV_SYS_ID"] = float(sysid)
        if old:  # metadata defaults that changed after v1.11 (px4-reference.md §3)
            self._values.update(RTL_CONE_ANG=0.0, RTL_MIN_DIST=5.0, NAV_LOITER_RAD=50.0)
            self._values["RTL_LAND_DELAY"] = -1.0
        self._path = path
        self._refuse_next: str | None = None  # "" = any name
        # The write refused by refuse_next: its retransmissions (the same PARAM_SET again, as a
        # ground station resends one whose echo is late) are refused too, as a vehicle that
        # rejects a value rejects it every time.
        self._refused: tuple[str, float] | None = None
        self.save_error: str | None = None  # the last failed write of the params file
        if path is not None:
            if os.path.lexists(path):  # False, never OSError, for a name too long
                self._load(path)
            self._values["MAV_SYS_ID"] = float(sysid)  # --sysid wins over a stored value
            try:  # fail at startup (exit 2), not on the first PARAM_SET in flight
                self._save(path)
            except UsageError as exc:
                raise ValueError(exc.message) from None
            except OSError as exc:
                raise ValueError(
                    f"--params-file {path}: cannot write it ({exc.strerror or exc}): "
                    "pass a writable file path"
                ) from None

    # -- reading ---------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def get(self, name: str) -> float:
        return self._values[name]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def ptype(self, name: str) -> ParamType:
        return SPECS_BY_NAME[name].ptype

    def snapshot(self) -> dict[str, float]:
        return dict(self._values)

    def as_mapping(self) -> Mapping[str, float]:
        return self._values

    def format(self, name: str) -> str:
        value = self._values[name]
        if self.ptype(name) is ParamType.INT32:
            return str(int(value))
        return repr(float(value))

    def wire_value(self, name: str, value: float | None = None) -> tuple[float, int]:
        """PARAM_VALUE's float field and type for `value` (default: the stored one)."""
        ptype = self.ptype(name)
        v = self._values[name] if value is None else value
        return PX4_BYTEWISE.encode(v, ptype), ptype.mav_type

    def shown(self, name: str, raw: float, mav_type: int) -> str:
        """A PARAM_SET's value as the log line shows it."""
        ptype = self.ptype(name)
        same_type = mav_type == ptype.mav_type
        sent = PX4_BYTEWISE.decode(raw, ptype) if same_type else raw
        as_int = same_type and ptype is ParamType.INT32 and math.isfinite(sent)
        return str(int(sent)) if as_int else repr(sent)

    # -- writing ---------------------------------------------------------------------------
    def refuse_next(self, name: str | None) -> None:
        self._refuse_next = name or ""

    def set_from_mavlink(self, name: str, raw: float, mav_type: int) -> tuple[SetOutcome, float]:
        """Apply a PARAM_SET; returns the outcome and the value to echo (decoded)."""
        if name not in self._values:
            return SetOutcome.UNKNOWN, math.nan
        ptype = self.ptype(name)
        sent = PX4_BYTEWISE.decode(raw, ptype) if mav_type == ptype.mav_type else math.nan
        if self._refused == (name, raw):
            return SetOutcome.REFUSED, self._values[name]  # the refused write, retransmitted
        if self._refuse_next is not None and self._refuse_next in ("", name):
            self._refuse_next = None
            self._refused = (name, raw)
            return SetOutcome.REFUSED, self._values[name]
        if self._refused is not None and self._refused[0] == name:
            self._refused = None  # another value for it: the refusal was of that write only
        if mav_type != ptype.mav_type:
            return SetOutcome.IGNORED, self._values[name]
        self.set(name, sent)
        return SetOutcome.STORED, self._values[name]

    def set(self, name: str, value: float) -> None:
        ptype = self.ptype(name)
        self._values[name] = float(int(value)) if ptype is ParamType.INT32 else float(value)
        if self._path is not None:
            try:
                self._save(self._path)
                self.save_error = None
            except (OSError, UsageError) as exc:  # keep flying; the simulator logs it
                why = exc.message if isinstance(exc, UsageError) else str(exc)
                self.save_error = f"cannot save --params-file {self._path}: {why}"

    # -- persistence -----------------------------------------------------------------------
    def _load(self, path: Path) -> None:
        """A file that is not ours is an error, never silently replaced by the defaults."""
        fix = "fix it, or delete it to start from the airframe's defaults"
        try:
            data = loads_json(read_text_file(path, "--params-file", "pass a JSON file path"))
        except UsageError as exc:
            raise ValueError(exc.message) from None
        except ValueError as exc:
            raise ValueError(f"--params-file {path}: not valid JSON ({exc}): {fix}") from None
        if not isinstance(data, dict):
            raise ValueError(f"--params-file {path}: expected a JSON object NAME: value; {fix}")
        for name, value in data.items():
            if name in self._values and isinstance(value, int | float) and not isinstance(
                value, bool
            ) and abs(value) < 1e38:  # finite and a float32; NaN fails the comparison too
                ptype = self.ptype(name)
                self._values[name] = float(int(value)) if ptype is ParamType.INT32 else float(value)

    def _save(self, path: Path) -> None:
        data: dict[str, float | int | None] = {}
        for name in self._names:
            v = self._values[name]
            if self.ptype(name) is ParamType.INT32:
                data[name] = int(v)
            else:
                data[name] = v if math.isfinite(v) else None
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, json.dumps(data, indent=1, sort_keys=True), what="--params-file")
