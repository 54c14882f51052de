"""PX4 parameter metadata rtlctl knows, per release.

PX4 stores whatever value it is sent (px4-reference.md §8), so this table is the only range check
there is: it must say what each PX4 release accepts, not what the newest one does. Facts come from
px4-reference.md §3 and §8 (PX4's rtl_params.c / navigator_params.c / commander_params.c).

A parameter's metadata differs between releases; `spec_for(name, release)` resolves the spec a
given autopilot has, `None` when that release does not have the parameter at all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

from rtlctl.base.paramcodec import ParamType

Release = tuple[int, int]

# Releases rtlctl knows about. An autopilot newer than NEWEST is treated as NEWEST.
KNOWN_RELEASES: tuple[Release, ...] = ((1, 11), (1, 12), (1, 13), (1, 14), (1, 15), (1, 16))
NEWEST: Release = KNOWN_RELEASES[-1]
OLDEST: Release = KNOWN_RELEASES[0]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter as one PX4 release defines it."""

    name: str
    type: ParamType
    unit: str  # "" when unitless
    default: float
    description: str
    minimum: float | None = None
    maximum: float | None = None
    # INT32 enumerations (value → meaning) and bitmasks (bit → meaning); empty when neither.
    values: dict[int, str] = field(default_factory=dict)
    bits: dict[int, str] = field(default_factory=dict)
    # NAV_LOITER_RAD: the sign carries the circling direction, the range applies to |value|.
    signed_magnitude: bool = False
    return_related: bool = True  # shown by `get-params` without --all
    # Integer width on the vehicle (ArduPilot has INT8/INT16 parameters that saturate); both
    # travel as INT32-class values, but validation must refuse what does not fit.
    int_bits: int = 32

    @property
    def type_name(self) -> str:
        """The parameter's own type as the autopilot names it: FLOAT, INT32, INT16, INT8."""
        if self.type is ParamType.FLOAT:
            return "FLOAT"
        return f"INT{self.int_bits}"

    def allowed_text(self) -> str:
        """What is allowed, as the user should read it in an error message."""
        if self.values:
            return "one of " + ", ".join(str(v) for v in sorted(self.values))
        if self.bits:
            return f"a bitmask of bits {', '.join(str(b) for b in sorted(self.bits))} " + (
                f"(an integer {int(self.minimum or 0)}–{int(self.maximum or 0)})"
            )
        unit = f" {self.unit}" if self.unit else ""
        kind = "an integer" if self.type is ParamType.INT32 else "a number"
        if self.signed_magnitude and self.minimum is not None and self.maximum is not None:
            return (
                f"{kind} with magnitude {_fmt(self.minimum)}–{_fmt(self.maximum)}{unit} "
                "(negative reverses the direction)"
            )
        if self.minimum is not None and self.maximum is not None:
            return f"{kind} from {_fmt(self.minimum)} to {_fmt(self.maximum)}{unit}"
        if self.minimum is not None:
            return f"{kind} ≥ {_fmt(self.minimum)}{unit}"
        if self.maximum is not None:
            return f"{kind} ≤ {_fmt(self.maximum)}{unit}"
        return kind


def _fmt(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class _Entry:
    """The newest spec plus how older releases differ."""

    newest: ParamSpec
    since: Release = OLDEST
    # (last release the override applies to, fields that differ there); checked oldest first.
    older: tuple[tuple[Release, dict[str, object]], ...] = ()
    # Values a PX4 1.16 SIH airframe boots with, where they differ from `default` (§8).
    boot: dict[str, float] = field(default_factory=dict)


_F = ParamType.FLOAT
_I = ParamType.INT32

_ENTRIES: tuple[_Entry, ...] = (
    _Entry(
        ParamSpec(
            "RTL_RETURN_ALT", _F, "m", 60.0,
            "Return altitude above the destination; a vehicle already higher returns at its "
            "own altitude",
            minimum=0.0,
        ),
        older=(((1, 13), {"maximum": 150.0}),),
        boot={"mc": 30.0, "fw": 100.0, "vtol": 60.0},
    ),
    _Entry(
        ParamSpec(
            "RTL_DESCEND_ALT", _F, "m", 30.0,
            "Altitude over the destination to descend to before the land delay / landing",
            minimum=0.0,
        ),
        older=(((1, 13), {"minimum": 2.0, "maximum": 100.0}),),
        boot={"mc": 10.0, "fw": 100.0, "vtol": 30.0},
    ),
    _Entry(
        ParamSpec(
            "RTL_LAND_DELAY", _F, "s", 0.0,
            "Time to hold at the descend altitude before landing; -1 holds forever (never lands)",
            minimum=-1.0,
        ),
        older=(((1, 11), {"default": -1.0}),),
        boot={"mc": 0.0, "fw": -1.0, "vtol": 0.0},
    ),
    _Entry(
        ParamSpec(
            "RTL_MIN_DIST", _F, "m", 10.0,
            "Horizontal distance from the destination inside which the cone limits the climb",
            minimum=0.5,
        ),
        older=(((1, 11), {"default": 5.0}),),
    ),
    _Entry(
        ParamSpec(
            "RTL_CONE_ANG", _I, "deg", 45.0,
            "Half-angle of the return cone around the destination; 0 = no cone (always climb "
            "to the return altitude), 90 = return at the current altitude",
            values={
                0: "no cone, always climb to the return altitude",
                25: "25 degrees",
                45: "45 degrees",
                65: "65 degrees",
                80: "80 degrees",
                90: "only climb to the descend altitude",
            },
        ),
        older=(((1, 11), {"default": 0.0}),),
    ),
    _Entry(
        ParamSpec(
            "RTL_LOITER_RAD", _F, "m", 80.0,
            "Radius of the fixed-wing loiter circle over the destination",
            minimum=25.0,
        ),
        since=(1, 12),
    ),
    _Entry(
        ParamSpec(
            "NAV_LOITER_RAD", _F, "m", 80.0,
            "Loiter radius (fixed-wing); up to PX4 1.11 also the Return circle; the sign sets "
            "the circling direction",
            minimum=25.0,
            maximum=1000.0,
            signed_magnitude=True,
        ),
        older=(((1, 11), {"default": 50.0, "signed_magnitude": False}),
               ((1, 15), {"signed_magnitude": False})),
    ),
    _Entry(
        ParamSpec(
            "NAV_ACC_RAD", _F, "m", 10.0,
            "Horizontal acceptance radius: how close counts as reached",
            minimum=0.05,
            maximum=200.0,
        ),
        boot={"mc": 2.0, "fw": 10.0, "vtol": 10.0},
    ),
    _Entry(
        ParamSpec(
            "COM_RC_OVERRIDE", _I, "", 1.0,
            "Stick override: bit 0 sticks take over auto modes incl. Return (not in a critical "
            "battery failsafe), bit 1 sticks take over Offboard; multicopter only",
            minimum=0.0,
            maximum=3.0,
            bits={0: "override in auto modes (Return included)", 1: "override in Offboard"},
        ),
    ),
    _Entry(
        ParamSpec(
            "COM_OF_LOSS_T", _F, "s", 1.0,
            "Offboard setpoint loss timeout before COM_OBL_RC_ACT applies",
            minimum=0.0,
            maximum=60.0,
        ),
    ),
    _Entry(
        ParamSpec(
            "COM_OBL_RC_ACT", _I, "", 0.0,
            "Action on offboard loss",
            values={
                0: "Position", 1: "Altitude", 2: "Manual", 3: "Return",
                4: "Land", 5: "Hold", 6: "Terminate", 7: "Disarm",
            },
        ),
    ),
    _Entry(
        ParamSpec(
            "RTL_TYPE", _I, "", 0.0,
            "Return type: 0 home/rally point, 1 mission landing if any, 2 along the mission "
            "path, 3 closest safe destination",
            values={0: "home or rally point", 1: "mission landing", 2: "mission path",
                    3: "closest safe destination"},
        ),
        boot={"mc": 0.0, "fw": 1.0, "vtol": 1.0},
    ),
    # Not Return parameters, but the flight model and `--set` users touch them. No range is
    # claimed where rtlctl does not know PX4's; only the type is checked.
    _Entry(ParamSpec("MPC_XY_CRUISE", _F, "m/s", 5.0, "Multicopter cruise speed in auto modes",
                     minimum=0.0, return_related=False)),
    _Entry(ParamSpec("MPC_Z_VEL_MAX_UP", _F, "m/s", 3.0, "Multicopter maximum climb rate",
                     minimum=0.0, return_related=False)),
    _Entry(ParamSpec("MPC_LAND_SPEED", _F, "m/s", 0.7, "Multicopter landing descent rate",
                     minimum=0.0, return_related=False)),
    _Entry(ParamSpec("MIS_TAKEOFF_ALT", _F, "m", 2.5, "Default take-off altitude",
                     minimum=0.0, return_related=False)),
    _Entry(ParamSpec("NAV_MC_ALT_RAD", _F, "m", 0.8, "Multicopter vertical acceptance radius",
                     minimum=0.0, return_related=False)),
    _Entry(ParamSpec("NAV_FW_ALT_RAD", _F, "m", 10.0, "Fixed-wing vertical acceptance radius",
                     minimum=0.0, return_related=False)),
    _Entry(ParamSpec("FW_AIRSPD_TRIM", _F, "m/s", 15.0, "Fixed-wing trim airspeed",
                     minimum=0.0, return_related=False)),
)

_BY_NAME: dict[str, _Entry] = {e.newest.name: e for e in _ENTRIES}

# The seed page's seven, in the order the named options list them.
SEED_SEVEN: tuple[str, ...] = (
    "RTL_RETURN_ALT",
    "RTL_DESCEND_ALT",
    "RTL_LAND_DELAY",
    "RTL_MIN_DIST",
    "RTL_CONE_ANG",
    "COM_RC_OVERRIDE",
    "NAV_LOITER_RAD",
)


def known_names() -> tuple[str, ...]:
    return tuple(_BY_NAME)


def return_related_names(release: Release | None = None) -> tuple[str, ...]:
    rel = clamp_release(release)
    return tuple(
        e.newest.name
        for e in _ENTRIES
        if e.newest.return_related and spec_for(e.newest.name, rel) is not None
    )


def clamp_release(release: Release | None) -> Release:
    """Unknown/None → newest; older than rtlctl knows → oldest; newer → newest."""
    if release is None:
        return NEWEST
    if release < OLDEST:
        return OLDEST
    return min(release, NEWEST)


def is_known(name: str) -> bool:
    return name in _BY_NAME


def spec_for(name: str, release: Release | None = None) -> ParamSpec | None:
    """The spec `release` of PX4 has for `name`; None if that release has no such parameter."""
    entry = _BY_NAME.get(name)
    if entry is None:
        return None
    rel = clamp_release(release)
    if rel < entry.since:
        return None
    spec = entry.newest
    # Apply the override of the oldest bracket that still covers `rel`.
    for last, fields in sorted(entry.older, key=lambda o: o[0]):
        if rel <= last:
            return replace(spec, **fields)  # type: ignore[arg-type]
    return spec


def boot_value(name: str, vehicle: str, release: Release | None = None) -> float | None:
    """What a PX4 1.16 SIH airframe of `vehicle` (mc|fw|vtol) boots with (px4-reference §8)."""
    entry = _BY_NAME.get(name)
    spec = spec_for(name, release)
    if entry is None or spec is None:
        return None
    return entry.boot.get(vehicle, spec.default)


def since(name: str) -> Release | None:
    entry = _BY_NAME.get(name)
    return None if entry is None else entry.since


def release_text(release: Release) -> str:
    return f"{release[0]}.{release[1]}"


@dataclass(frozen=True)
class Catalogue:
    """One autopilot family's parameter metadata, as the validation and workflows ask for it
    (PX4's is this module; ArduPilot's is rtlctl/core/autopilots/ardupilot_params.py)."""

    family: str  # "PX4", "ArduPilot": named in range errors
    spec_for: Callable[[str, Release | None], ParamSpec | None]
    is_known: Callable[[str], bool]
    known_names: Callable[[], tuple[str, ...]]
    since: Callable[[str], Release | None]
    clamp_release: Callable[[Release | None], Release]
    return_related_names: Callable[[Release | None], tuple[str, ...]]
    example_name: str = "RTL_RETURN_ALT"

    def label(self, release: Release) -> str:
        return f"{self.family} {release_text(release)}"


PX4_CATALOGUE = Catalogue(
    family="PX4",
    spec_for=spec_for,
    is_known=is_known,
    known_names=known_names,
    since=since,
    clamp_release=clamp_release,
    return_related_names=return_related_names,
)
