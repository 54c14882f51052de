"""The fallback's safety decisions, as pure functions of plain data.

Why separate from the executor: each decision here is the difference between yielding to the
pilot and fighting them, so each gets its own test without a vehicle. The executor only asks
"may I start?", "must I stop, and why?" and "what happens if the link drops?".

The rules (px4-reference.md §2, §3, §5):
- never start on the ground, without a global position or without home (PX4 refuses Return then);
- the vehicle leaving Offboard for any reason ends the fallback at once: a mode the pilot selects
  (Position, Altitude, Manual) means "pilot has control" (exit 5), anything else is a failsafe or
  another ground station (exit 6);
- sticks moved where COM_RC_OVERRIDE lets sticks take over a return (bit 0: auto modes, which
  the fallback stands in for; bit 1: Offboard itself) are a takeover too, except while landing
  on a critical battery, where PX4 ignores the sticks as well;
- a critical battery sends the fallback straight to landing, as PX4's failsafe does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from rtlctl.base.errors import ModeChangedError, PilotTookOverError, RefusedError, RtlctlError
from rtlctl.base.snapshot import FlightMode, Snapshot

PILOT_MODES = frozenset({FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL})
STICK_OVERRIDE_FRACTION = 0.3  # PX4's COM_RC_STICK_OV default: 30 % of full deflection
DEFAULT_CRITICAL_BATTERY_FRACTION = 0.07  # PX4's BAT_CRIT_THR default

# COM_OBL_RC_ACT values (px4-reference.md §3) → what the vehicle does.
OFFBOARD_LOSS_ACTIONS: dict[int, str] = {
    0: "switches to Position mode",
    1: "switches to Altitude mode",
    2: "switches to Manual mode",
    3: "starts Return",
    4: "lands where it is",
    5: "holds where it is",
    6: "TERMINATES the flight (motors off, parachute if fitted)",
    7: "DISARMS — the motors stop and it falls",
}
DANGEROUS_LOSS_ACTIONS = frozenset({6, 7})


class StopKind(StrEnum):
    PILOT = "pilot"
    MODE = "mode"
    LINK = "link"


@dataclass(frozen=True)
class Stop:
    """Why the fallback must stop sending, and the error that reports it."""

    kind: StopKind
    error: RtlctlError

    @property
    def message(self) -> str:
        return self.error.message


def refusal(snapshot: Snapshot) -> RefusedError | None:
    """Why the fallback must not start now (exit 4), or None. Checked before anything is sent."""
    if not snapshot.connected:
        return RefusedError(
            "the vehicle is not connected: the fallback needs a live link; check the link"
        )
    if not snapshot.armed or snapshot.on_ground:
        return RefusedError(
            "the vehicle is on the ground: a return only starts in the air (PX4 does nothing "
            "either); take off first"
        )
    if snapshot.position is None or snapshot.gps_fix_type < 3:
        return RefusedError(
            "the vehicle has no global position (needs a 3D GPS fix): the fallback flies by GPS; "
            "wait for the fix"
        )
    if snapshot.home is None:
        return RefusedError(
            "the vehicle has no home position: the fallback needs it as the destination; wait "
            "for home to be set (a GPS fix at arming)"
        )
    return None


def mode_verdict(mode: FlightMode, allowed: frozenset[FlightMode]) -> Stop | None:
    """None while the vehicle is in a mode the fallback expects; otherwise why it must stop."""
    if mode in allowed or mode is FlightMode.UNKNOWN:
        return None
    if mode in PILOT_MODES:
        return Stop(
            StopKind.PILOT,
            PilotTookOverError(
                f"pilot has control: the vehicle switched to {mode.value}; rtlctl stopped "
                "sending setpoints and sends nothing more"
            ),
        )
    return Stop(
        StopKind.MODE,
        ModeChangedError(
            f"the vehicle left Offboard for {mode.value} (a failsafe or another ground "
            "station): rtlctl stopped flying it and sends nothing more; check the vehicle's "
            "messages and fly it from there"
        ),
    )


def sticks_stop() -> Stop:
    return Stop(
        StopKind.PILOT,
        PilotTookOverError(
            "pilot has control: the sticks moved; rtlctl stopped sending setpoints and handed "
            "the vehicle to Position mode"
        ),
    )


def sticks_take_over(com_rc_override: int | None, *, critical_battery: bool) -> bool:
    """Whether moved sticks end the fallback (PX4: bit 0 auto modes, bit 1 Offboard)."""
    if critical_battery:
        return False  # PX4 ignores the sticks in a critical-battery failsafe
    bits = 1 if com_rc_override is None else int(com_rc_override)
    return bool(bits & 0b11)


def sticks_moved(
    baseline: Sequence[float], current: Sequence[float], threshold: float = STICK_OVERRIDE_FRACTION
) -> bool:
    """Sticks (normalised to [-1, 1]) moved more than `threshold` from where they were when the
    fallback started: a stick already held off-centre is not a takeover, moving it is."""
    return any(abs(c - b) > threshold for b, c in zip(baseline, current, strict=False))


def battery_critical(battery_percent: float | None, critical_fraction: float | None) -> bool:
    if battery_percent is None:
        return False
    fraction = DEFAULT_CRITICAL_BATTERY_FRACTION if critical_fraction is None else critical_fraction
    return battery_percent <= fraction * 100.0


@dataclass(frozen=True)
class LinkLossAction:
    """What the vehicle does when rtlctl's setpoints stop arriving."""

    timeout_s: float | None  # COM_OF_LOSS_T; None when the vehicle has no such parameter
    action: int | None  # COM_OBL_RC_ACT

    @property
    def dangerous(self) -> bool:
        return self.action in DANGEROUS_LOSS_ACTIONS

    @property
    def does(self) -> str:
        if self.action is None:
            return "does whatever its firmware does (COM_OBL_RC_ACT not found)"
        text = OFFBOARD_LOSS_ACTIONS.get(self.action, f"does action {self.action} (unknown)")
        return f"{text} (COM_OBL_RC_ACT {self.action})"

    @property
    def summary(self) -> str:
        after = (
            f"{self.timeout_s:g} s (COM_OF_LOSS_T)"
            if self.timeout_s is not None
            else "its offboard timeout (COM_OF_LOSS_T not found)"
        )
        return f"if rtlctl's setpoints stop arriving for {after}, the vehicle {self.does}"


def link_loss_warnings(loss: LinkLossAction, com_rc_override: int | None) -> list[str]:
    """What to tell the user before the fallback starts; loud lines first."""
    lines: list[str] = []
    if loss.dangerous:
        lines.append(
            f"DANGER: {loss.summary}. Set COM_OBL_RC_ACT to 0 (Position), 4 (Land) or 5 (Hold) "
            "before relying on the fallback over a radio link."
        )
    else:
        lines.append(f"Link loss: {loss.summary}.")
    if loss.action == 3:
        lines.append(
            "WARNING: the offboard-loss action is Return, which this autopilot may lack; set "
            "COM_OBL_RC_ACT to 4 (Land) or 5 (Hold)."
        )
    bits = 1 if com_rc_override is None else int(com_rc_override)
    if bits & 0b10:
        lines.append("Sticks take over Offboard on this vehicle (COM_RC_OVERRIDE bit 1).")
    elif bits & 0b01:
        lines.append(
            "Sticks do not take over Offboard on this vehicle (COM_RC_OVERRIDE bit 1 clear): "
            "rtlctl watches the sticks and hands over to Position when they move."
        )
    else:
        lines.append(
            "Sticks do not take over a return on this vehicle (COM_RC_OVERRIDE 0); switch the "
            "mode on the transmitter to take control."
        )
    return lines
