"""Validation of requested parameter values, before anything is sent.

PX4 stores out-of-range values as sent (px4-reference.md §8): a typo here flies an aircraft into
trees. So every name, type, number and range is checked up front, the first problem becomes one
line naming the field, the value and what is allowed, and nothing is written.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping, Sequence

from rtlctl.base.errors import UsageError
from rtlctl.base.paramcodec import ParamType, float32_text, to_float32
from rtlctl.core.catalogue import (
    PX4_CATALOGUE,
    Catalogue,
    ParamSpec,
    Release,
)
from rtlctl.core.settings import Setting, Target, Value

MAX_NAME_LEN = 16  # MAVLink param_id is char[16]
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
C_CAST_EXACT = 2**24  # a float32 holds every integer up to this, and not all beyond
FLOAT_REL_TOL = 1e-5
_FLOAT32_MAX = 3.4028234663852886e38
_NUMBER = re.compile(r"^[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?$", re.ASCII)
_NOT_FINITE = re.compile(r"^[+-]?\.?(nan|inf|infinity)$", re.IGNORECASE)
_WITH_UNIT = re.compile(r"^[+-]?[0-9.]*[0-9][0-9.]*\s*[A-Za-z/%°]+$", re.ASCII)
_NAME = re.compile(r"^[A-Za-z0-9_]+$")



def values_match(ptype: ParamType, a: Value, b: Value) -> bool:
    """Read-back comparison: exact for INT32, relative 1e-5 for FLOAT (float32 on the wire)."""
    if ptype is ParamType.INT32:
        return int(a) == int(b) and float(a) == float(b)
    fa, fb = float(a), float(b)
    if math.isnan(fa) or math.isnan(fb):
        return False
    return math.isclose(fa, fb, rel_tol=FLOAT_REL_TOL, abs_tol=1e-9)


def format_value(ptype: ParamType | None, value: Value | None) -> str:
    """Shortest text that reads back as the same float32 (or the integer)."""
    if value is None:
        return "—"
    if ptype is ParamType.INT32:
        return str(int(value))
    return float32_text(float(value))



def closest_name(name: str, candidates: Iterable[str]) -> str | None:
    pool = list(dict.fromkeys(candidates))
    upper = {c.upper(): c for c in pool}
    if name.upper() in upper:
        return upper[name.upper()]
    match = difflib.get_close_matches(name.upper(), list(upper), n=1, cutoff=0.6)
    return upper[match[0]] if match else None


def _where(s: Setting) -> str:
    return f"{s.origin}: {s.name}"


def parse_number(s: Setting) -> float:
    """A finite number or a UsageError; "60m", "", NaN, inf and booleans are errors."""
    raw = s.raw
    if isinstance(raw, bool):
        raise UsageError(f"{_where(s)} = {raw!r} is a boolean, not a number; write a number")
    if raw is None:
        raise UsageError(f"{_where(s)} is empty; give a number")
    if isinstance(raw, int):
        if abs(raw) > 2**63:
            raise UsageError(f"{_where(s)} is too large a number; write one that fits INT32")
        value = float(raw)
    elif isinstance(raw, float):
        value = raw
    elif isinstance(raw, str):
        text = raw.strip()
        if not text:
            raise UsageError(f"{_where(s)} is empty; give a number")
        if _NOT_FINITE.match(text):
            raise UsageError(f"{_where(s)} = {raw!r} is not a finite number; write a number")
        if not _NUMBER.match(text):
            hint = ""
            if _WITH_UNIT.match(text):
                hint = " (leave out the unit)"
            raise UsageError(
                f"{_where(s)} = {raw!r} is not a number{hint}; write e.g. 40 or 12.5"
            )
        value = float(text)
    else:
        raise UsageError(f"{_where(s)} = {raw!r} is not a number; write a number")
    if not math.isfinite(value):
        raise UsageError(f"{_where(s)} = {raw!r} is not a finite number; write a number")
    return value


def _check_range(s: Setting, spec: ParamSpec, value: float, release: Release,
                 cat: Catalogue = PX4_CATALOGUE) -> None:
    bad = False
    if spec.values:
        bad = int(value) not in spec.values
    else:
        magnitude = abs(value) if spec.signed_magnitude else value
        if spec.minimum is not None and magnitude < spec.minimum:
            bad = True
        if spec.maximum is not None and magnitude > spec.maximum:
            bad = True
    if bad:
        unit = f" {spec.unit}" if spec.unit and not spec.values else ""
        raise UsageError(
            f"{_where(s)} = {_raw_text(s)}{unit} is out of range for "
            f"{cat.label(release)}; allowed: {spec.allowed_text()}"
        )


def _raw_text(s: Setting) -> str:
    return str(s.raw).strip() if isinstance(s.raw, str) else repr(s.raw)


def _typed(s: Setting, ptype: ParamType, value: float, int_bits: int = 32,
           c_cast: bool = False) -> Value:
    """The value in the parameter's own type. ArduPilot saturates INT16/INT8 silently and
    C-casts integers into a float32 (exact only up to 2^24), so both are refused here."""
    if ptype is ParamType.INT32:
        name = f"INT{int_bits}"
        if value != math.floor(value):
            raise UsageError(
                f"{_where(s)} = {_raw_text(s)} is not an integer; {s.name} is {name}, "
                "write a whole number"
            )
        low, high = -(2 ** (int_bits - 1)), 2 ** (int_bits - 1) - 1
        if not low <= value <= high:
            raise UsageError(
                f"{_where(s)} = {_raw_text(s)} does not fit in {name} ({low}..{high})"
                + ("; the vehicle would store another value" if int_bits < 32 else "")
            )
        if c_cast and abs(value) > C_CAST_EXACT:
            raise UsageError(
                f"{_where(s)} = {_raw_text(s)} cannot be sent exactly: ArduPilot carries "
                f"integers as float32, exact only up to ±{C_CAST_EXACT}"
            )
        return int(value)
    if abs(value) > _FLOAT32_MAX:
        raise UsageError(f"{_where(s)} = {_raw_text(s)} does not fit in a float32 parameter")
    return to_float32(value)


def check_name_syntax(s: Setting) -> None:
    if not s.name or not _NAME.match(s.name) or len(s.name) > MAX_NAME_LEN:
        raise UsageError(
            f"{s.origin}: {s.name!r} is not a parameter name; names are up to "
            f"{MAX_NAME_LEN} letters, digits and underscores (e.g. RTL_RETURN_ALT)"
        )


def validate_offline(settings: Sequence[Setting], release: Release | None = None,
                     cat: Catalogue = PX4_CATALOGUE, *, c_cast: bool = False) -> list[Target]:
    """Everything that can be checked without a vehicle; raises UsageError on the first problem.

    A name rtlctl has no metadata for is not an error yet (`--set` takes any parameter the
    vehicle has), unless it is so close to a known name that it is surely a typo of it.
    """
    rel = cat.clamp_release(release)
    seen: dict[str, Setting] = {}
    targets: list[Target] = []
    for s in settings:
        check_name_syntax(s)
        if s.name in seen:
            first = seen[s.name]
            raise UsageError(
                f"{s.origin}: {s.name} is also given by {first.origin}; give it once"
            )
        seen[s.name] = s
        value = parse_number(s)
        if cat.is_known(s.name):
            spec = cat.spec_for(s.name, rel)
            if spec is None:  # this release lacks it; the vehicle phase skips or fails it
                spec = cat.spec_for(s.name, None)
            assert spec is not None
            _check_declared_type(s, spec.type, cat)
            typed = _typed(s, spec.type, value, spec.int_bits, c_cast)
            _check_range(s, spec, typed,
                         rel if cat.spec_for(s.name, rel) else _since(s.name, cat), cat)
            targets.append(Target(s.name, spec.type, typed, s.origin, spec))
        else:
            suggestion = closest_name(s.name, cat.known_names())
            if suggestion is not None and (
                suggestion.upper() == s.name.upper()
                or difflib.SequenceMatcher(None, s.name.upper(), suggestion).ratio() >= 0.85
            ):
                raise UsageError(
                    f"{s.origin}: unknown parameter {s.name}; did you mean {suggestion}?"
                )
            ptype = s.declared_type
            typed = _typed(s, ptype, value, c_cast=c_cast) if ptype is not None else value
            targets.append(Target(s.name, ptype, typed, s.origin, None))
    return targets


def _since(name: str, cat: Catalogue = PX4_CATALOGUE) -> Release:
    r = cat.since(name)
    assert r is not None
    return r


def _check_declared_type(s: Setting, ptype: ParamType, cat: Catalogue = PX4_CATALOGUE) -> None:
    if s.declared_type is not None and s.declared_type is not ptype:
        raise UsageError(
            f"{_where(s)} is declared {s.declared_type.value} but {cat.family}'s {s.name} is "
            f"{ptype.value}; fix the type column ({_QGC_TYPE_HINT[ptype]})"
        )


_QGC_TYPE_HINT = {ParamType.FLOAT: "9 for FLOAT", ParamType.INT32: "6 for INT32"}


def resolve_against_vehicle(
    targets: Sequence[Target],
    settings: Mapping[str, Setting],
    vehicle_types: Mapping[str, ParamType],
    release: Release | None,
    cat: Catalogue = PX4_CATALOGUE,
    *,
    c_cast: bool = False,
    vehicle_bits: Mapping[str, int] | None = None,
) -> tuple[list[Target], list[str]]:
    """Check the targets against what the connected autopilot has.

    Returns the targets the vehicle has (typed as the vehicle says) and the names it lacks.
    Raises UsageError for a name that neither rtlctl nor the vehicle knows (with the closest
    name), for a type the vehicle disagrees with, and for a value out of the range of the
    vehicle's own release.
    """
    rel = cat.clamp_release(release)
    present: list[Target] = []
    missing: list[str] = []
    for t in targets:
        s = settings[t.name]
        vtype = vehicle_types.get(t.name)
        if vtype is None:
            if t.spec is None:
                suggestion = closest_name(t.name, [*cat.known_names(), *vehicle_types])
                fix = f"did you mean {suggestion}?" if suggestion else "check the spelling"
                raise UsageError(
                    f"{t.origin}: unknown parameter {t.name} (this autopilot does not have it "
                    f"either); {fix}"
                )
            missing.append(t.name)
            continue
        spec = cat.spec_for(t.name, rel) if t.spec is not None else None
        if spec is not None and spec.type is not vtype:
            # The vehicle is what will store it; trust its type, keep only the value check.
            spec = None
        if s.declared_type is not None and s.declared_type is not vtype:
            raise UsageError(
                f"{_where(s)} is declared {s.declared_type.value} but this autopilot's "
                f"{t.name} is {vtype.value}; fix the type column ({_QGC_TYPE_HINT[vtype]})"
            )
        value = parse_number(s)
        bits = spec.int_bits if spec is not None else (vehicle_bits or {}).get(t.name, 32)
        typed = _typed(s, vtype, value, bits, c_cast)
        if spec is not None:
            _check_range(s, spec, typed, rel, cat)
        present.append(Target(t.name, vtype, typed, t.origin, spec))
    return present, missing

