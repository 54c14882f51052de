"""The terminal view of a check: one line per step (✔ / ✘ / !), then one verdict line."""

from __future__ import annotations

from rtlctl.checklist.result import CheckReport, Status, StepResult


def step_line(r: StepResult) -> str:
    # Two spaces after the name, always: scripts cut the name there (examples/field-check.sh).
    head = f"{r.status.symbol} {r.index:>2}. {r.name:<18}  {r.measured_text}"
    if r.expected_text and r.expected_text != "—":
        head += f"  [{r.expected_text}]"
    if r.status in (Status.FAIL, Status.WARN, Status.SKIPPED):
        head += f"\n       {r.message}"
    return head


def verdict_line(report: CheckReport) -> str:
    n = len(report.results)
    failed = report.count(Status.FAIL)
    warned = report.count(Status.WARN)
    skipped = report.count(Status.SKIPPED)
    if report.passed:
        extra = f", {warned} with warnings" if warned else ""
        return f"PASS: {report.checklist}: {n}/{n} steps passed{extra}"
    parts = [f"{failed} failed"]
    if skipped:
        parts.append(f"{skipped} skipped")
    return f"FAIL: {report.checklist}: {', '.join(parts)} of {n} steps"
