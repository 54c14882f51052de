"""A requested parameter value as the user wrote it, and the same value once validated.

Plain data shared by the parameter feature and the autopilot families (which translate
neutral names into their own), so it lives below both.
"""

from __future__ import annotations

from dataclasses import dataclass

from rtlctl.base.paramcodec import ParamType
from rtlctl.core.catalogue import ParamSpec

Value = int | float


@dataclass(frozen=True)
class Setting:
    """One requested value as the user wrote it, with where it came from (for messages)."""

    name: str
    raw: object  # str from files/options, int/float/bool/None from YAML
    origin: str  # "--return-alt", "--set", "profile.yaml line 4"
    declared_type: ParamType | None = None  # QGC .params carries a type column


@dataclass(frozen=True)
class Target:
    """A validated value. `spec` is None for a parameter rtlctl has no metadata for."""

    name: str
    type: ParamType | None  # None only until resolved against the vehicle
    value: Value
    origin: str
    spec: ParamSpec | None
