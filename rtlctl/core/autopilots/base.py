"""What every autopilot family rtlctl talks to must say about itself (pure, no I/O).

Code elsewhere asks the vehicle's `Autopilot` object ("which integer encoding?", "may I run
`return` here?", "what is RTL called?") instead of testing "is this PX4?", so a second family is
one module, and a command the family cannot do right is refused in one place — before anything is
sent — instead of half-working (the ArduCopter that was told "nothing was written", exit 0, while
its return altitude stayed 15 m).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum

from rtlctl.core.catalogue import Catalogue
from rtlctl.core.returnlogic import Rule


class Command(StrEnum):
    """The vehicle commands, as the user types them (and the fallback, which flies)."""

    STATUS = "status"
    SET_PARAMS = "set-params"
    GET_PARAMS = "get-params"
    DIFF = "diff"
    PLAN = "plan"
    RETURN = "return"
    WATCH = "watch"
    CHECK = "check"
    FALLBACK = "fallback"
    RALLY_SET = "rally set"
    RALLY_GET = "rally get"
    RALLY_CLEAR = "rally clear"


class IntEncoding(StrEnum):
    """How an integer parameter travels in PARAM_SET/PARAM_VALUE's float field."""

    BYTEWISE = "bytewise"  # PX4: the int32's bits reinterpreted as a float32
    C_CAST = "c-cast"  # ArduPilot: (float)value — exact only up to 2^24


@dataclass(frozen=True)
class NativeParam:
    """One autopilot's parameter for a neutral key; `scale` native units per neutral unit."""

    name: str
    scale: int = 1
    unit: str = ""


@dataclass(frozen=True)
class Autopilot:
    """One autopilot family as rtlctl supports it."""

    family: str  # "PX4", "ArduPilot": the name users and JSON see
    mav_autopilot: int  # HEARTBEAT.autopilot
    encoding: IntEncoding
    # vehicle type (mc|fw|vtol|other) → the commands rtlctl does right on it; a type missing
    # here is not supported at all (only `status`, which reads and changes nothing)
    supported: Mapping[str, frozenset[Command]]
    catalogue: Catalogue
    # neutral profile key → this family's parameters for it, preferred first (the first the
    # vehicle's release has is used); a key missing here has no equivalent on this family
    neutral: Mapping[str, tuple[NativeParam, ...]]
    # the return rule a release of this family flies (AUTOPILOT_VERSION.flight_sw_version →
    # Rule); None when rtlctl cannot tell
    rule_for: Callable[[int], Rule | None] = lambda _version: None
    # the parameters a plan of this family's rule reads (its own names)
    plan_param_names: tuple[str, ...] = ()
    # HEARTBEAT.custom_mode of its Return; its own name for the mode numbers
    return_custom_mode: int | None = None
    mode_names: Mapping[int, str] = field(default_factory=dict)
    # the parameter every build with Return has (any one of them); and how setpoints are flown
    return_param_names: tuple[str, ...] = ()
    setpoints_basis: str = ""
    firmware_names: Mapping[str, str] = field(default_factory=dict)  # "mc" → "ArduCopter"
    return_mode_name: str = "Return"
    # AP_Rally keeps a point's altitude as an int16 of whole metres (MissionItemProtocol_Rally
    # truncates MISSION_ITEM_INT.z) and, before its alt-frame flags, above home only: a point
    # it cannot store exactly is refused before sending. False: stored as sent (PX4's float)
    rally_whole_m_above_home: bool = False
    # the parameter that says which stored destinations Return considers (PX4's RTL_TYPE);
    # None: the rally points only (ArduCopter's AP_Rally)
    destination_param: str | None = None

    def firmware(self, vehicle_type: str) -> str:
        """The firmware's own name for this vehicle: "PX4", "ArduCopter", "ArduPlane"."""
        return self.firmware_names.get(vehicle_type, self.family)

    def label(self, vehicle_type: str, release: str | None) -> str:
        name = self.firmware(vehicle_type)
        return f"{name} {release}" if release else f"{name} (release unknown)"

    def own_mode_name(self, custom_mode: int) -> str | None:
        """The autopilot's own name for HEARTBEAT.custom_mode (ArduCopter's LOITER, not rtlctl's
        HOLD), what its pilots and its ground stations call it; None when rtlctl's names are the
        autopilot's (PX4)."""
        if not self.mode_names:
            return None
        return self.mode_names.get(int(custom_mode), f"mode {int(custom_mode)}")

    def supports(self, vehicle_type: str, command: Command) -> bool:
        if command is Command.STATUS:
            return True
        return command in self.supported.get(vehicle_type, frozenset())


ALL_COMMANDS = frozenset(Command)
