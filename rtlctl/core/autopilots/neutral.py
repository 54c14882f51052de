"""rtlctl's neutral profile keys and their translation to one autopilot's own parameters.

A profile written as `return_alt_m: 40` means the same on every autopilot: RTL_RETURN_ALT 40 on
PX4, RTL_ALT 4000 (cm) on ArduCopter 4.6, RTL_ALT_M 40 on 4.7. The translation is exact or it
refuses (40.123 m is not a whole number of centimetres) — a rounded value is a value the crew did
not ask for. A key with no equivalent on the connected autopilot is a usage error, never silently
skipped: the crew must not fly believing something is configured that is not.

Two pairs look alike and are kept apart on purpose: PX4's descend altitude (descend, wait, then
land) is not ArduCopter's final altitude (hover there for good when above 0), so
`descend_alt_m` and `final_alt_m` are different keys; the wait over home before landing
(`land_delay_s`, alias `loiter_time_s`) is the same idea on both.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation

from rtlctl.base.errors import UsageError
from rtlctl.core.autopilots.base import Autopilot, NativeParam
from rtlctl.core.settings import Setting


@dataclass(frozen=True)
class NeutralKey:
    key: str
    unit: str  # "m", "s", "m/s", "" — the neutral unit the value is written in
    meaning: str
    aliases: tuple[str, ...] = ()


KEYS: tuple[NeutralKey, ...] = (
    NeutralKey("return_alt_m", "m", "return altitude above home"),
    NeutralKey("descend_alt_m", "m", "PX4: descend to this over home, wait, then land"),
    NeutralKey("final_alt_m", "m", "ArduCopter: final altitude over home; 0 = land"),
    NeutralKey("land_delay_s", "s", "wait over home before landing", aliases=("loiter_time_s",)),
    NeutralKey("climb_min_m", "m", "climb at least this much before returning"),
    NeutralKey("cone_slope", "", "ArduCopter: slope of the cone above home (0 = off)"),
    NeutralKey("speed_m_s", "m/s", "horizontal return speed (0 = the waypoint speed)"),
)
_BY_NAME: dict[str, NeutralKey] = {
    name: k for k in KEYS for name in (k.key, *k.aliases)
}

# What to write instead where an autopilot has no equivalent (for the error message).
_INSTEAD: dict[tuple[str, str], str] = {
    ("PX4", "final_alt_m"): "PX4 lands after RTL_DESCEND_ALT and RTL_LAND_DELAY; use "
                            "descend_alt_m and land_delay_s",
    ("ArduPilot", "descend_alt_m"): "ArduCopter descends from the return altitude straight to "
                                    "final_alt_m (0 = land); use final_alt_m",
}


def neutral_key(name: str) -> NeutralKey | None:
    return _BY_NAME.get(name)


def is_neutral(name: str) -> bool:
    return name in _BY_NAME


def _scaled(s: Setting, native: NativeParam, key: NeutralKey) -> str:
    """The value in native units, exactly (Decimal), as text for the normal validation."""
    raw = s.raw
    if isinstance(raw, bool) or raw is None or native.scale == 1:
        return raw if isinstance(raw, str) else repr(raw)  # validation reports the problem
    try:
        number = Decimal(str(raw).strip())
    except InvalidOperation:
        return str(raw)  # not a number: parse_number says so, naming the field
    if not number.is_finite():
        return str(raw)
    value = number * native.scale
    if value != value.to_integral_value():
        raise UsageError(
            f"{s.origin}: {key.key} = {raw} {key.unit} is {native.name} {value.normalize()} "
            f"{native.unit}, not a whole number; {native.name} holds whole {native.unit}"
        )
    return str(int(value))


def translate(
    settings: Sequence[Setting],
    autopilot: Autopilot,
    others: Sequence[Autopilot],
    label: str,
    has: Callable[[str], bool],
) -> list[Setting]:
    """Neutral keys → this autopilot's parameters; another family's names → a UsageError.

    `has(name)`: the vehicle's release has this parameter — picks 4.7's metre names over 4.6's
    centimetre ones. `label` names the vehicle in messages ("ArduCopter 4.6.3").
    """
    out: list[Setting] = []
    for s in settings:
        key = neutral_key(s.name)
        if key is None:
            _refuse_foreign(s, autopilot, others, label)
            out.append(s)
            continue
        candidates = autopilot.neutral.get(key.key, ())
        if not candidates:
            instead = _INSTEAD.get((autopilot.family, key.key),
                                   "remove it, or put it under the section of the autopilot "
                                   "that has it")
            raise UsageError(
                f"{s.origin}: {s.name} ({key.meaning}) has no equivalent on {label}: "
                f"{instead}; nothing was sent"
            )
        native = next((c for c in candidates if has(c.name)), candidates[-1])
        out.append(Setting(native.name, _scaled(s, native, key), f"{s.origin} ({s.name})"))
    _refuse_twice(out)
    return out


def _refuse_twice(settings: Sequence[Setting]) -> None:
    """Two entries that end as one parameter (`return_alt_m: 40` and `RTL_RETURN_ALT: 50`, or
    `params: {land_delay_s: 2}` and `px4: {RTL_LAND_DELAY: 7}`): which one is meant cannot be
    guessed, so neither is taken — the message names both lines."""
    seen: dict[str, Setting] = {}
    for s in settings:
        first = seen.get(s.name)
        if first is not None:
            raise UsageError(
                f"{first.origin} and {s.origin} both set {s.name}; give it once; nothing was "
                "sent"
            )
        seen[s.name] = s


def _refuse_foreign(s: Setting, autopilot: Autopilot, others: Sequence[Autopilot],
                    label: str) -> None:
    """RTL_RETURN_ALT sent to an ArduCopter would be "skipped" — refuse it and say what to
    write instead."""
    if autopilot.catalogue.is_known(s.name):
        return
    for other in others:
        if other is autopilot or not other.catalogue.is_known(s.name):
            continue
        keys = [k for k, natives in other.neutral.items() if any(n.name == s.name for n in natives)]
        hint = "use this autopilot's own parameter"
        if keys and autopilot.neutral.get(keys[0]):
            here = " or ".join(n.name for n in autopilot.neutral[keys[0]])
            hint = f"write the neutral key {keys[0]} instead (→ {here} here)"
        raise UsageError(
            f"{s.origin}: {s.name} is a {other.family} parameter and this vehicle is {label}; "
            f"{hint}, or put it under '{other.family.lower()}:' in a YAML profile; nothing "
            "was sent"
        )


def native_settings(settings: Sequence[Setting], autopilot: Autopilot, label: str,
                    release: tuple[int, int] | None) -> list[Setting]:
    """`translate` for a vehicle of `release` (None: rtlctl's default release of the family)."""
    from rtlctl.core.autopilots import FAMILIES

    cat = autopilot.catalogue
    rel = cat.clamp_release(release)
    return translate(settings, autopilot, FAMILIES, label,
                     lambda name: cat.spec_for(name, rel) is not None)
