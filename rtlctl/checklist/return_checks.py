"""Steps about the return itself: the planned return altitude and whether anyone can fly it.

The altitude comes from `rtlctl.core.planning` (the code `rtlctl plan` runs), so a checklist and
`plan` can never disagree. Whether Return is available is judged from what the vehicle says
about itself, without sending it anything that could change it (see `ReturnSupport`): first its
list of available modes (MAVLink standard modes, PX4 >= 1.15), the only evidence that tells a
build without Return from a normal PX4; then, where that is not supported, identity and
parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

from rtlctl.base.snapshot import Snapshot
from rtlctl.checklist.model import DestinationStep, ReturnAltitudeStep, ReturnAvailableStep
from rtlctl.checklist.result import Outcome, outcome
from rtlctl.core.planning import PlanReport, destination_to_dict

EVIDENCE_MODES = "available_modes"  # the autopilot's AVAILABLE_MODES list
EVIDENCE_IDENTITY = "identity_and_params"  # release and RTL parameters (the older heuristic)


@dataclass(frozen=True)
class ReturnSupport:
    """Can this vehicle return? `None` means "not known"; `basis` says how it was judged."""

    has_return: bool | None
    return_basis: str
    offboard: bool | None
    offboard_basis: str
    evidence: str = EVIDENCE_IDENTITY


@dataclass(frozen=True)
class ModeListing:
    """What the autopilot's AVAILABLE_MODES answer said (plain data from the adapter)."""

    received: int  # messages received
    number_modes: int  # what the autopilot said it has
    has_return: bool
    has_offboard: bool

    @property
    def complete(self) -> bool:
        return self.received > 0 and self.received == self.number_modes


def judge_return_support(listing: ModeListing | None, heuristic: ReturnSupport) -> ReturnSupport:
    """The mode list decides when it can; otherwise the identity/parameter heuristic does.

    - Return listed → has Return. A complete list without Return → no Return; Offboard is then
      judged from the same list.
    - No list (the protocol is unsupported, e.g. PX4 < 1.15), or an incomplete one without
      Return (answers lost) → the heuristic, with the reason in its basis.
    """
    if listing is not None and (listing.has_return or listing.complete):
        count = f"{listing.number_modes} modes"
        if listing.has_return:
            basis = f"AVAILABLE_MODES lists Return ({count})"
        else:
            basis = f"AVAILABLE_MODES does not list Return ({count})"
        offboard_basis = (
            "AVAILABLE_MODES lists Offboard"
            if listing.has_offboard
            else "AVAILABLE_MODES does not list Offboard"
        )
        return ReturnSupport(
            listing.has_return, basis, listing.has_offboard, offboard_basis, EVIDENCE_MODES
        )
    if listing is None:
        why = "no AVAILABLE_MODES (protocol not supported)"
    elif listing.received == 0:
        why = "AVAILABLE_MODES accepted but none arrived"
    else:
        why = (
            f"AVAILABLE_MODES incomplete ({listing.received} of {listing.number_modes}, "
            "no Return among them)"
        )
    return ReturnSupport(
        heuristic.has_return,
        f"{why}; {heuristic.return_basis}",
        heuristic.offboard,
        heuristic.offboard_basis,
        EVIDENCE_IDENTITY,
    )


def check_return_altitude(
    step: ReturnAltitudeStep, report: PlanReport | None, why_not: str = ""
) -> Outcome:
    exp: dict[str, float] = {}
    exp_txt: list[str] = []
    if step.min_m is not None:
        exp["min_m"] = step.min_m
        exp_txt.append(f"≥ {step.min_m:g} m")
    if step.max_m is not None:
        exp["max_m"] = step.max_m
        exp_txt.append(f"≤ {step.max_m:g} m")
    if report is None:
        return outcome(
            [why_not or "cannot plan the return"],
            {"return_altitude_m": None},
            exp,
            "—",
            ", ".join(exp_txt),
        )
    plan = report.plan
    alt = plan.return_alt_m
    fails: list[str] = []
    if step.min_m is not None and alt < step.min_m:
        fails.append(f"return altitude {alt:.1f} m is below {step.min_m:g} m")
    if step.max_m is not None and alt > step.max_m:
        fails.append(f"return altitude {alt:.1f} m is above {step.max_m:g} m")
    measured = {
        "return_altitude_m": round(alt, 3),
        "rule": plan.rule.value,
        "case": plan.return_altitude.case.name.lower(),
        "distance_m": round(report.start.distance_m, 2),
        "altitude_m": round(report.start.altitude_m, 2),
    }
    start = report.start
    origin = f"from {start.distance_m:.0f} m out at {start.altitude_m:.0f} m"
    m_txt = f"{alt:.1f} m {origin} (rule {plan.rule.value}: {plan.return_altitude.case.value})"
    return outcome(fails, measured, exp, m_txt, ", ".join(exp_txt))


def check_destination(
    step: DestinationStep, report: PlanReport | None, why_not: str = ""
) -> Outcome:
    """Where Return would go from the step's start, against `expect`; a destination PX4 cannot
    use (a rally point in frame 6, RTL_TYPE 2 with no mission) fails whatever is expected."""
    exp: dict[str, object] = {}
    exp_txt = "a destination PX4 can use"
    if step.expect is not None:
        exp["expect"] = step.expect.value
        exp_txt = f"{step.expect.value}, usable by PX4"
    if step.start_offset is not None:
        exp["from"] = list(step.start_offset)
    dest = report.destination if report is not None else None
    if report is None or dest is None:
        return outcome(
            [why_not or "cannot tell where Return would go (no position or home)"],
            {"destination": None}, exp, "—", exp_txt,
        )
    fails: list[str] = []
    if dest.hazard is not None:
        fails.append(dest.hazard)
    if step.expect is not None and dest.kind is not step.expect:
        fails.append(f"Return would go to {dest.label}, not {step.expect.value}: {dest.reason}")
    origin = "from here"
    if step.start_offset is not None:
        n, e, up = step.start_offset
        origin = f"from N {n:g} m, E {e:g} m, {up:g} m up"
    m_txt = f"{dest.label} {origin} ({dest.reason})"
    return outcome(
        fails, {"destination": destination_to_dict(dest)}, exp, m_txt, exp_txt,
        ok_message=f"Return goes to {dest.label} {origin}: {dest.reason}",
    )


def check_return_available(
    step: ReturnAvailableStep,
    support: ReturnSupport,
    snap: Snapshot | None = None,
    hazard: str | None = None,
) -> Outcome:
    """Available = someone can fly it now: PX4 rejects Return (and the fallback refuses) without a
    global position and a home, so those are part of the verdict; so is a destination PX4
    cannot use (`hazard`: a rally point in frame 6, RTL_TYPE 2 with no mission)."""
    missing = []
    if snap is not None:
        missing = [w for w, v in (("position", snap.position), ("home", snap.home)) if v is None]
    measured: dict[str, object] = {
        "has_return": support.has_return,
        "return_basis": support.return_basis,
        "offboard": support.offboard,
        "offboard_basis": support.offboard_basis,
        "evidence": support.evidence,
    }
    measured["position"] = snap is not None and snap.position is not None
    measured["home"] = snap is not None and snap.home is not None
    expected = {"allow_fallback": step.allow_fallback}
    exp_txt = "autopilot Return" + (" or the offboard fallback" if step.allow_fallback else "")
    if missing:
        return outcome(
            [f"Return needs GPS and a home position: no {' and no '.join(missing)} yet"],
            measured,
            expected,
            f"no {' and no '.join(missing)}",
            exp_txt,
        )
    measured["destination_hazard"] = hazard
    if support.has_return and hazard is not None:
        return outcome(
            [f"Return would not come back: {hazard}"],
            measured,
            expected,
            f"Return: {support.return_basis}; its destination is unusable",
            exp_txt,
        )
    if support.has_return:
        return outcome(
            [],
            measured,
            expected,
            f"Return: {support.return_basis}",
            exp_txt,
            ok_message=f"the autopilot has Return ({support.return_basis})",
        )
    no_return = (
        f"no Return mode ({support.return_basis})"
        if support.has_return is False
        else f"Return not known ({support.return_basis})"
    )
    if not step.allow_fallback:
        return outcome(
            [no_return + "; this step requires the autopilot's own Return"],
            measured,
            expected,
            no_return,
            exp_txt,
        )
    if support.offboard:
        return outcome(
            [],
            measured,
            expected,
            f"{no_return}; Offboard: {support.offboard_basis}",
            exp_txt,
            warnings=[
                f"{no_return}; the offboard fallback can fly it (`rtlctl return --fallback auto`)"
            ],
        )
    return outcome(
        [f"{no_return}, and Offboard is not available ({support.offboard_basis})"],
        measured,
        expected,
        f"{no_return}; Offboard: {support.offboard_basis}",
        exp_txt,
    )
