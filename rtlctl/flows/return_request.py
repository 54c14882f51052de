"""What `rtlctl return` and `rtlctl watch` are asked to do, checked before anything connects.

Kept apart from rtlctl.flows.returning so that the command line can be parsed and checked while
the flow's modules still load on a thread beside the connection (issue 17: the trigger at the
speed of the link).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from rtlctl.base.errors import UsageError
from rtlctl.core.returnlogic import Rule


class FallbackChoice(StrEnum):
    AUTO = "auto"  # only when Return is refused as unsupported or never engages
    NEVER = "never"
    FORCE = "force"  # skip the autopilot's Return


def parse_fallback(text: str) -> FallbackChoice:
    try:
        return FallbackChoice(text.strip().lower())
    except ValueError:
        raise UsageError(f"--fallback {text!r}: use auto, never or force") from None


@dataclass(frozen=True)
class ReturnRequest:
    connect_url: str
    timeout_s: float = 10.0
    watch: bool = False
    fallback: FallbackChoice = FallbackChoice.AUTO
    rule: Rule | None = None
    record: Path | None = None
    as_json: bool = False
    yes: bool = False
    accept_unsafe_destination: bool = False  # send Return even to a destination PX4 cannot use
    rally_file: str | None = None  # rally points for an autopilot that cannot store them
    # The fallback's endless hold (RTL_LAND_DELAY -1) handed to the autopilot's Hold after this
    # many seconds, so that a fleet supervisor can land it in turn (return --all --separation).
    fallback_hold_s: float | None = None


def check_request(req: ReturnRequest, stdin_is_tty: bool) -> None:
    """Usage checks that need no vehicle (exit 2, nothing sent)."""
    if req.record is not None:
        from rtlctl.ui.record import check_path

        check_path(req.record)
    if not (req.yes or stdin_is_tty):
        raise UsageError(
            "stdin is not a terminal, so return cannot ask for confirmation; pass --yes to "
            "send Return without asking"
        )
    if not math.isfinite(req.timeout_s) or req.timeout_s <= 0:
        raise UsageError(f"--timeout {req.timeout_s}: give a positive number of seconds")
