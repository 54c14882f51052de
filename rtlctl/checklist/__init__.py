"""Scripted field checklists (`rtlctl check`): model, loader, checks, runner, reports."""

from rtlctl.checklist.loader import ChecklistError, load_checklist, parse_checklist
from rtlctl.checklist.model import Checklist, Step
from rtlctl.checklist.result import CheckReport, Status, StepResult
from rtlctl.checklist.runner import Probe, RunOptions, run_checklist

__all__ = [
    "CheckReport",
    "Checklist",
    "ChecklistError",
    "Probe",
    "RunOptions",
    "Status",
    "Step",
    "StepResult",
    "load_checklist",
    "parse_checklist",
    "run_checklist",
]
