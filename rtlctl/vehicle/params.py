"""Typed parameter access: every value carries the type PX4 stores it as.

PX4 keeps INT32 and FLOAT parameters apart and silently ignores a write of the wrong type
(px4-reference.md §8), so a value without its type is a bug waiting to happen. MAVSDK's typed calls
check the echo's type (WRONG_TYPE) and value (TIMEOUT after five resends); those results are
turned into one-line errors here. Float values come back as float32; they are shown as the
shortest decimal that is the same float32 (0.1, not 0.10000000149011612).
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.param import Param, ParamError

from rtlctl.base.errors import LinkLostError, RefusedError, RtlctlError, TimeoutError_, UsageError
from rtlctl.base.paramcodec import ParamType, shortest_float32
from rtlctl.vehicle._threads import call_blocking

MAX_NAME_LEN = 16


@dataclass(frozen=True)
class ParamValue:
    name: str
    value: float | int
    type: ParamType


class UnknownParamError(UsageError):
    """The vehicle does not answer for this name: PX4 sends no reply for names it lacks."""

    def __init__(self, name: str) -> None:
        super().__init__(
            f"the vehicle has no parameter {name} (no answer within MAVSDK's 3 s): check the "
            "spelling, or this firmware does not have it"
        )
        self.name = name


class ParamWrongTypeError(UsageError):
    def __init__(self, name: str, sent: ParamType) -> None:
        other = ParamType.FLOAT if sent == ParamType.INT32 else ParamType.INT32
        super().__init__(
            f"{name} is not {sent} on the vehicle (it is {other}); write it as {other}"
        )
        self.name = name


def _check_name(name: str) -> None:
    if not name or len(name) > MAX_NAME_LEN:
        raise UsageError(
            f"parameter name {name!r} is not 1-{MAX_NAME_LEN} characters: check the spelling"
        )


def _error(exc: ParamError, name: str, action: str, type_: ParamType | None) -> RtlctlError:
    result = exc.result.name
    if result in ("CONNECTION_ERROR", "NO_SYSTEM"):
        return LinkLostError(
            f"cannot {action} {name}: the vehicle is not connected; check the link"
        )
    if result == "PARAM_NAME_TOO_LONG":
        return UsageError(f"parameter name {name!r} is longer than {MAX_NAME_LEN} characters")
    if result in ("WRONG_TYPE", "TYPE_MISMATCH") and type_ is not None:
        return ParamWrongTypeError(name, type_)
    if result == "DOES_NOT_EXIST":
        return UnknownParamError(name)
    if result in ("READ_ONLY", "PERMISSION_DENIED"):
        return RefusedError(f"the vehicle does not allow writing {name} ({result})")
    if result == "VALUE_OUT_OF_RANGE":
        return RefusedError(f"the vehicle rejected the value for {name} as out of range")
    if result == "TIMEOUT" and action == "write":
        return RefusedError(
            f"the vehicle did not confirm {name} (TIMEOUT: no matching echo after 5 tries): "
            "it may not have this parameter, or it kept another value; read it back and check "
            "the link"
        )
    if result == "TIMEOUT":
        return UnknownParamError(name)
    return RefusedError(f"cannot {action} {name} ({result}); check the link and retry")


async def get_param(plugin: Param, name: str, type_: ParamType | None = None) -> ParamValue:
    """Read one parameter; with no `type_` it tries FLOAT, then INT32 on WRONG_TYPE."""
    _check_name(name)
    order: tuple[ParamType, ...] = (type_,) if type_ else (ParamType.FLOAT, ParamType.INT32)
    last: ParamError | None = None
    for candidate in order:
        try:
            if candidate == ParamType.INT32:
                value: float | int = int(await call_blocking(plugin.get_param_int, name))
            else:
                value = shortest_float32(float(await call_blocking(plugin.get_param_float, name)))
            return ParamValue(name, value, ParamType(candidate))
        except ParamError as exc:
            last = exc
            if exc.result.name not in ("WRONG_TYPE", "TYPE_MISMATCH") or type_ is not None:
                break
    assert last is not None
    raise _error(last, name, "read", type_) from None


async def set_param(plugin: Param, name: str, value: float | int, type_: ParamType) -> None:
    """Write with the typed call; returns once the vehicle echoed this value and type."""
    _check_name(name)
    try:
        if type_ == ParamType.INT32:
            if isinstance(value, float) and not value.is_integer():
                raise UsageError(f"{name} is INT32: {value} is not a whole number")
            await call_blocking(plugin.set_param_int, name, int(value))
        else:
            await call_blocking(plugin.set_param_float, name, float(value))
    except ParamError as exc:
        raise _error(exc, name, "write", type_) from None


async def get_all_params(plugin: Param) -> dict[str, ParamValue]:
    """Every parameter the vehicle lists (one PARAM_REQUEST_LIST; slow on a radio link)."""
    everything = await call_blocking(plugin.get_all_params)
    params: dict[str, ParamValue] = {}
    for p in everything.int_params:
        params[p.name] = ParamValue(p.name, int(p.value), ParamType.INT32)
    for p in everything.float_params:
        params[p.name] = ParamValue(p.name, shortest_float32(float(p.value)), ParamType.FLOAT)
    if not params:
        raise TimeoutError_(
            "the vehicle sent no parameter list: check the link, then retry (a radio link may "
            "need a longer wait)"
        )
    return params


PROBE_TIMEOUT_S = 2.0
PROBE_RESEND_S = 0.3
_MAV_PARAM_TYPE_REAL32 = 9
_INT_PARAM_TYPES = {1, 2, 3, 4, 5, 6}  # UINT8..INT32 (PX4 uses INT32 = 6)


async def probe_params(
    direct: MavlinkDirect, sysid: int, names: tuple[str, ...], timeout_s: float = PROBE_TIMEOUT_S
) -> dict[str, ParamType]:
    """Which of `names` the vehicle has, and their types, in one pipelined burst.

    Why: PX4 does not answer for a name it lacks, and MAVSDK serialises parameter requests with
    a 3 s timeout each, so asking MAVSDK for a few missing names takes many seconds. Here every
    PARAM_REQUEST_READ goes out at once (re-sent every PROBE_RESEND_S for names still unheard)
    and only the answers' names and types are used; values are then read through MAVSDK's typed
    calls. A name unheard after `timeout_s` is reported absent (on a very lossy link a present
    one could be missed; at 30 % loss each way the chance is below 1 %).
    """
    loop = asyncio.get_running_loop()
    found: dict[str, ParamType] = {}
    wanted = set(names)

    def on_value(msg: Any, _user_data: Any) -> None:
        try:
            if msg.system_id != sysid:
                return
            fields = json.loads(msg.fields_json)
            name = str(fields.get("param_id", "")).rstrip("\x00")
            if name in wanted:
                ptype = (
                    ParamType.INT32
                    if int(fields.get("param_type", 0)) in _INT_PARAM_TYPES
                    else ParamType.FLOAT
                )
                loop.call_soon_threadsafe(found.setdefault, name, ptype)
        except Exception:
            pass  # never raise into MAVSDK's thread

    handle = direct.subscribe_message("PARAM_VALUE", on_value)
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            for name in names:
                if name not in found:
                    fields = {
                        "target_system": sysid,
                        "target_component": 1,
                        "param_id": name,
                        "param_index": -1,
                    }
                    message = MavlinkMessage(
                        "PARAM_REQUEST_READ", 0, 0, sysid, 1, json.dumps(fields)
                    )
                    await call_blocking(direct.send_message, message)
            wait_until = min(deadline, time.monotonic() + PROBE_RESEND_S)
            while time.monotonic() < wait_until and len(found) < len(wanted):
                await asyncio.sleep(0.01)
            if len(found) == len(wanted) or time.monotonic() >= deadline:
                break
    finally:
        direct.unsubscribe_message(handle)
    return dict(found)


async def read_params(
    plugin: Param, direct: MavlinkDirect, sysid: int, names: tuple[str, ...]
) -> tuple[dict[str, ParamValue], list[str]]:
    """The named parameters the vehicle has (typed), and the names it lacks — fast either way."""
    types = await probe_params(direct, sysid, names)
    values: dict[str, ParamValue] = {}
    missing: list[str] = []
    for name in names:
        if name not in types:
            missing.append(name)
            continue
        values[name] = await get_param(plugin, name, types[name])
    return values, missing
