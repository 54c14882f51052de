"""The params step: does the vehicle hold the profile's values (the `rtlctl diff` comparison)?

The comparison itself belongs to rtlctl.params (the same code `rtlctl diff` runs); this module only
turns its rows into a verdict, so a checklist and `diff` always agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from rtlctl.checklist.model import ParamsStep
from rtlctl.checklist.result import Outcome, outcome

MAX_LISTED = 4  # differences named in the one-line message; --json has them all


@dataclass(frozen=True)
class ParamRow:
    name: str
    want: str  # the profile's value, as text
    have: str | None  # the vehicle's value; None: the vehicle lacks the parameter
    matches: bool


def check_params(
    step: ParamsStep, rows: Sequence[ParamRow], *, applied_message: str = ""
) -> Outcome:
    differ = [r for r in rows if not r.matches and r.have is not None]
    missing = [r for r in rows if r.have is None]
    measured = {
        "checked": len(rows),
        "differ": {r.name: {"vehicle": r.have, "profile": r.want} for r in differ},
        "missing": [r.name for r in missing],
    }
    expected = {"profile": str(step.profile), "apply": step.apply}
    fails: list[str] = []
    if differ:
        listed = ", ".join(f"{r.name} {r.have} (profile {r.want})" for r in differ[:MAX_LISTED])
        more = f" and {len(differ) - MAX_LISTED} more" if len(differ) > MAX_LISTED else ""
        fix = "" if step.apply else f"; apply it with `rtlctl set-params {step.profile}`"
        fails.append(f"{len(differ)} differ: {listed}{more}{fix}")
    warnings = []
    if missing:
        warnings.append(
            f"the vehicle lacks {', '.join(r.name for r in missing)} (not on this firmware)"
        )
    if applied_message and fails:
        fails.insert(0, applied_message)
    elif applied_message and warnings:
        warnings.insert(0, applied_message)
    m_txt = (
        f"{len(rows) - len(differ) - len(missing)}/{len(rows)} match"
        + (f", {len(differ)} differ" if differ else "")
        + (f", {len(missing)} missing" if missing else "")
    )
    ok_message = applied_message or f"the vehicle matches {step.profile.name}"
    return outcome(
        fails,
        measured,
        expected,
        m_txt,
        f"matches {step.profile.name}",
        ok_message=ok_message,
        warnings=warnings,
    )
