"""JUnit XML for CI dashboards: one <testcase> per step, written atomically.

Atomic (temp file + rename in the same folder) so a dashboard polling the file never reads half a
report, and an interrupted run leaves the previous report intact.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from rtlctl.base.outpaths import ensure_writable, write_atomically
from rtlctl.checklist.result import CheckReport, Status


def junit_xml(report: CheckReport) -> str:
    suite = _suite(report)
    ET.indent(suite)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suite, "unicode") + "\n"


def junit_fleet_xml(reports: Sequence[tuple[int, CheckReport]]) -> str:
    """`check --all`: one <testsuite> per vehicle (named "CHECKLIST sysid N") in <testsuites>."""
    suites = ET.Element(
        "testsuites",
        {
            "tests": str(sum(len(r.results) for _s, r in reports)),
            "failures": str(sum(r.count(Status.FAIL) for _s, r in reports)),
        },
    )
    for sysid, report in reports:
        suite = _suite(report, f"{report.checklist} sysid {sysid}")
        suites.append(suite)
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, "unicode") + "\n"


def _suite(report: CheckReport, name: str | None = None) -> ET.Element:
    suite = ET.Element(
        "testsuite",
        {
            "name": name or report.checklist,
            "tests": str(len(report.results)),
            "failures": str(report.count(Status.FAIL)),
            "errors": "0",
            "skipped": str(report.count(Status.SKIPPED)),
            "time": f"{report.duration_s:.3f}",
        },
    )
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", {"name": "file", "value": report.path})
    for key, value in report.vehicle.items():
        ET.SubElement(props, "property", {"name": f"vehicle.{key}", "value": str(value)})
    for r in report.results:
        case = ET.SubElement(
            suite,
            "testcase",
            {
                "classname": f"{report.checklist}.{r.type}",
                "name": f"{r.index:02d} {r.name}",
                "time": f"{r.duration_s:.3f}",
                "line": str(r.line),
            },
        )
        detail = f"measured: {r.measured_text}\nexpected: {r.expected_text}\n{r.message}"
        if r.status is Status.FAIL:
            failure = ET.SubElement(case, "failure", {"message": r.message, "type": r.type})
            failure.text = detail
        elif r.status is Status.SKIPPED:
            ET.SubElement(case, "skipped", {"message": r.message})
        out = ET.SubElement(case, "system-out")
        out.text = detail if r.status is not Status.WARN else f"WARNING: {detail}"
    return suite


def check_writable(path: str | Path) -> None:
    """Before connecting: a report that cannot be written must not cost the crew a whole run."""
    ensure_writable(path, "--junit", "report.xml")


def write_junit(path: str | Path, report: CheckReport | str) -> None:
    """Write one report's XML (or XML already made, e.g. junit_fleet_xml) atomically."""
    text = report if isinstance(report, str) else junit_xml(report)
    check_writable(path)
    write_atomically(path, text, what="--junit")
