"""ArduCopter's Return (RTL) parameters, as 4.5/4.6 and 4.7 define them.

ArduPilot stores whatever it is sent — RTL_ALT −5 and RTL_CONE_SLOPE −3 alike, INT16/INT8 values
saturate, RTL_LOIT_TIME ≥ 2^31 crashed the SITL (ardupilot-reference.md) — so these documented
ranges (ArduCopter/Parameters.cpp) are the only guard there is. 4.7 renamed the centimetre
parameters to metres (RTL_ALT → RTL_ALT_M, …); `spec_for` answers per release, and the neutral
profile keys pick whichever name the connected vehicle lists.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rtlctl.base.paramcodec import ParamType
from rtlctl.core.catalogue import Catalogue, ParamSpec, Release

KNOWN_RELEASES: tuple[Release, ...] = ((4, 5), (4, 6), (4, 7))
OLDEST: Release = KNOWN_RELEASES[0]
NEWEST: Release = KNOWN_RELEASES[-1]
METRE_NAMES_SINCE: Release = (4, 7)

_F = ParamType.FLOAT
_I = ParamType.INT32


@dataclass(frozen=True)
class _Entry:
    spec: ParamSpec
    since: Release = OLDEST
    until: Release | None = None  # last release that has it (renamed after)
    boot: dict[str, float] = field(default_factory=dict)


_ENTRIES: tuple[_Entry, ...] = (
    _Entry(ParamSpec("RTL_ALT", _I, "cm", 1500,
                     "Return altitude above home; a vehicle already higher returns at its own "
                     "altitude (0 = the current altitude)", minimum=0, maximum=300000),
           until=(4, 6)),
    _Entry(ParamSpec("RTL_ALT_FINAL", _I, "cm", 0,
                     "Final altitude over home after the loiter; 0 = land and disarm, above 0 "
                     "= hover there until the pilot takes over", minimum=0, maximum=1000,
                     int_bits=16),
           until=(4, 6)),
    _Entry(ParamSpec("RTL_CLIMB_MIN", _I, "cm", 0,
                     "Climb at least this much before returning", minimum=0, maximum=3000,
                     int_bits=16),
           until=(4, 6)),
    _Entry(ParamSpec("RTL_SPEED", _I, "cm/s", 0,
                     "Horizontal return speed; 0 = WPNAV_SPEED", minimum=0, maximum=2000,
                     int_bits=16),
           until=(4, 6)),
    _Entry(ParamSpec("RTL_ALT_M", _F, "m", 15.0,
                     "Return altitude above home; a vehicle already higher returns at its own "
                     "altitude (0 = the current altitude)", minimum=0.0, maximum=3000.0),
           since=METRE_NAMES_SINCE),
    _Entry(ParamSpec("RTL_ALT_FINAL_M", _F, "m", 0.0,
                     "Final altitude over home after the loiter; 0 = land and disarm",
                     minimum=0.0, maximum=10.0),
           since=METRE_NAMES_SINCE),
    _Entry(ParamSpec("RTL_CLIMB_MIN_M", _F, "m", 0.0,
                     "Climb at least this much before returning", minimum=0.0, maximum=30.0),
           since=METRE_NAMES_SINCE),
    _Entry(ParamSpec("RTL_SPEED_MS", _F, "m/s", 0.0,
                     "Horizontal return speed; 0 = the waypoint speed", minimum=0.0,
                     maximum=20.0),
           since=METRE_NAMES_SINCE),
    _Entry(ParamSpec("RTL_CONE_SLOPE", _F, "", 3.0,
                     "Slope of the cone above home that limits the climb near home; 0 = off "
                     "(below 0.5 is treated as off)", minimum=0.0, maximum=10.0)),
    _Entry(ParamSpec("RTL_LOIT_TIME", _I, "ms", 5000,
                     "Loiter over home before the final descent", minimum=0, maximum=60000)),
    _Entry(ParamSpec("RTL_ALT_TYPE", _I, "", 0, "Return altitude reference",
                     values={0: "relative to home", 1: "terrain"}, int_bits=8)),
    _Entry(ParamSpec("WPNAV_SPEED", _I, "cm/s", 1000, "Waypoint horizontal speed (RTL_SPEED 0 "
                     "uses it)", minimum=20, maximum=2000, return_related=False),
           until=(4, 6)),
)

_BY_NAME: dict[str, _Entry] = {e.spec.name: e for e in _ENTRIES}


def clamp_release(release: Release | None) -> Release:
    if release is None:
        return (4, 6)  # the release measured (ardupilot-reference.md)
    if release < OLDEST:
        return OLDEST
    return min(release, NEWEST)


def is_known(name: str) -> bool:
    return name in _BY_NAME


def known_names() -> tuple[str, ...]:
    return tuple(_BY_NAME)


def since(name: str) -> Release | None:
    entry = _BY_NAME.get(name)
    return None if entry is None else entry.since


def spec_for(name: str, release: Release | None = None) -> ParamSpec | None:
    """The spec ArduCopter `release` has for `name`; None if that release lacks it."""
    entry = _BY_NAME.get(name)
    if entry is None:
        return None
    if release is None:  # any release: metadata only (names differ, specs do not)
        return entry.spec
    rel = clamp_release(release)
    if rel < entry.since or (entry.until is not None and rel > entry.until):
        return None
    return entry.spec


def return_related_names(release: Release | None = None) -> tuple[str, ...]:
    rel = clamp_release(release)
    return tuple(e.spec.name for e in _ENTRIES
                 if e.spec.return_related and spec_for(e.spec.name, rel) is not None)


ARDUPILOT_CATALOGUE = Catalogue(
    family="ArduCopter",
    spec_for=spec_for,
    is_known=is_known,
    known_names=known_names,
    since=since,
    clamp_release=clamp_release,
    return_related_names=return_related_names,
    example_name="RTL_ALT",
)
