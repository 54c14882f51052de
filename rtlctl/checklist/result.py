"""What a step found: status, the measured values, the thresholds, one line for humans.

Kept as plain data so the terminal view, `--json` and `--junit` render the same facts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

from rtlctl.checklist.model import Step


class Status(StrEnum):
    PASS = "pass"
    FAIL = "fail"
    WARN = "warn"  # passed, with a caveat the crew should read
    SKIPPED = "skipped"  # not run: an earlier step failed and the checklist has stop_on_fail

    @property
    def symbol(self) -> str:
        return {Status.PASS: "✔", Status.FAIL: "✘", Status.WARN: "!", Status.SKIPPED: "!"}[self]

    @property
    def ok(self) -> bool:
        return self in (Status.PASS, Status.WARN)


@dataclass(frozen=True)
class Outcome:
    """A step's verdict before it is placed in the report (index, name and timing added later)."""

    status: Status
    measured: dict[str, Any]
    expected: dict[str, Any]
    measured_text: str
    expected_text: str
    message: str


def outcome(
    failures: list[str],
    measured: dict[str, Any],
    expected: dict[str, Any],
    measured_text: str,
    expected_text: str,
    *,
    ok_message: str = "ok",
    warnings: list[str] | None = None,
) -> Outcome:
    """FAIL if any failure, WARN if only warnings, else PASS; the message lists the reasons."""
    if failures:
        return Outcome(
            Status.FAIL, measured, expected, measured_text, expected_text, "; ".join(failures)
        )
    if warnings:
        return Outcome(
            Status.WARN, measured, expected, measured_text, expected_text, "; ".join(warnings)
        )
    return Outcome(Status.PASS, measured, expected, measured_text, expected_text, ok_message)


@dataclass(frozen=True)
class StepResult:
    index: int  # 1-based position in the checklist
    type: str
    name: str
    line: int
    status: Status
    measured: dict[str, Any]
    expected: dict[str, Any]
    measured_text: str
    expected_text: str
    message: str
    duration_s: float = 0.0

    @classmethod
    def of(cls, index: int, step: Step, out: Outcome, duration_s: float = 0.0) -> StepResult:
        return cls(
            index,
            step.type,
            step.title,
            step.line,
            out.status,
            out.measured,
            out.expected,
            out.measured_text,
            out.expected_text,
            out.message,
            duration_s,
        )

    def skipped(self) -> StepResult:
        return replace(self, status=Status.SKIPPED)

    def as_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "type": self.type,
            "name": self.name,
            "line": self.line,
            "status": self.status.value,
            "measured": self.measured,
            "expected": self.expected,
            "measured_text": self.measured_text,
            "expected_text": self.expected_text,
            "message": self.message,
            "duration_s": round(self.duration_s, 3),
        }


@dataclass(frozen=True)
class CheckReport:
    checklist: str
    path: str
    results: tuple[StepResult, ...]
    vehicle: dict[str, Any] = field(default_factory=dict)
    duration_s: float = 0.0

    @property
    def passed(self) -> bool:
        return all(r.status.ok for r in self.results)

    def count(self, status: Status) -> int:
        return sum(1 for r in self.results if r.status is status)

    @property
    def verdict(self) -> str:
        return "pass" if self.passed else "fail"

    def as_json(self) -> dict[str, Any]:
        return {
            "checklist": self.checklist,
            "file": self.path,
            "status": self.verdict,
            "counts": {s.value: self.count(s) for s in Status},
            "vehicle": self.vehicle,
            "duration_s": round(self.duration_s, 3),
            "steps": [r.as_json() for r in self.results],
        }
