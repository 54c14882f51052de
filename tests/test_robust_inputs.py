"""Issue 20 §5: ambiguous input is refused with the lines of both sides; '' is never "not given";
deeply nested JSON is one line and exit 2. Each runs the real `python -m rtlctl`."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO, SimProcess

pytestmark = pytest.mark.timeout(180)


def rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, cwd=str(REPO), stdin=subprocess.DEVNULL, timeout=120)


def one_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("rtlctl: "), proc.stderr
    return lines[0]


@pytest.mark.parametrize(("body", "lines"), [
    ("params:\n  return_alt_m: 40\n  RTL_RETURN_ALT: 50\n", (3, 4)),
    ("params:\n  land_delay_s: 2\npx4:\n  RTL_LAND_DELAY: 7\n", (3, 5)),
], ids=["neutral-and-native", "params-and-px4-section"])
def test_two_entries_for_one_parameter_are_refused_with_both_lines(
        sim: SimProcess, tmp_path: Path, body: str, lines: tuple[int, int]) -> None:
    profile = tmp_path / "twice.yaml"
    profile.write_text("format: rtlctl-profile/1\n" + body)
    before = {n: sim.param(n) for n in ("RTL_RETURN_ALT", "RTL_LAND_DELAY")}
    proc = rtlctl("set-params", str(profile), "--yes", "--connect", sim.connect_url)
    line = one_line(proc)
    assert proc.returncode == 2, line
    assert f"line {lines[0]}" in line and f"line {lines[1]}" in line, line
    assert "nothing was sent" in line
    assert {n: sim.param(n) for n in before} == before
    assert not [ln for ln in sim.log_lines() if ln.startswith("param_set")]


@pytest.mark.parametrize("args", [
    ["plan", "--from", "150,0,20", "--profile", ""],
    ["plot", "flight.csv", "-o", ""],
    ["sim", "--home", ""],
    ["plan", "--from", "150,0,20", "--profile", "  "],
], ids=["plan-profile", "plot-o", "sim-home", "plan-profile-blank"])
def test_an_empty_value_is_refused_not_taken_as_not_given(args: list[str]) -> None:
    proc = rtlctl(*args)
    line = one_line(proc)
    assert proc.returncode == 2, line
    assert "''" in line or "'  '" in line, line


@pytest.mark.parametrize("option", ["--mission", "--rally"])
@pytest.mark.parametrize("depth", [40, 5000, 200_000])
def test_deeply_nested_json_is_exit_2_not_a_recursion_error(tmp_path: Path, option: str,
                                                            depth: int) -> None:
    plan = tmp_path / "deep.plan"
    plan.write_text('{"fileType": "Plan", "mission": ' + "[" * depth + "]" * depth + "}")
    proc = rtlctl("plan", "--from", "150,0,20", option, str(plan))
    line = one_line(proc)
    assert proc.returncode == 2, line
    assert "RecursionError" not in proc.stderr and "nested" in line, line


def test_the_json_reader_bounds_depth_for_everyone() -> None:
    import json

    from rtlctl.base.inputs import MAX_NESTING, loads_json

    assert loads_json("[" * MAX_NESTING + "]" * MAX_NESTING) is not None
    assert loads_json('["' + "[" * 40 + '"]') == ["[" * 40]  # brackets in a string
    with pytest.raises(json.JSONDecodeError):
        loads_json("[" * (MAX_NESTING + 1) + "]" * (MAX_NESTING + 1))
