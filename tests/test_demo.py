"""`rtlctl demo` runs to touchdown as the README says (the sim runs in-process, sped up)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.flight
def test_demo_runs_to_the_end_exit_0(tmp_path: Path) -> None:
    record = tmp_path / "demo.csv"
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "demo", "--json", "--speedup", "10", "--record",
         str(record)],
        cwd=REPO, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    records = [json.loads(x) for x in result.stdout.splitlines()]
    assert records[0]["event"] == "start" and records[0]["planned_return_alt_m"] == 40.0
    assert records[-1]["event"] == "summary" and records[-1]["final_phase"] == "LANDED"
    assert "applied default.yaml" in result.stderr
    assert "[t s] stamps are wall-clock seconds" in result.stderr  # which clock the eta is
    assert "pass 10× faster here" in result.stderr
    assert len(record.read_text().splitlines()) > 10


def test_demo_with_a_missing_profile_is_a_usage_error(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "demo", "--profile", str(tmp_path / "nope.yaml")],
        cwd=REPO, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60,
    )
    assert result.returncode == 2 and "no such file" in result.stderr


def test_demo_says_which_clock_each_time_is() -> None:
    from rtlctl.flows.demo import clock_note

    assert "wall-clock" in clock_note(4.0) and "4× faster" in clock_note(4.0)
    assert "all real seconds" in clock_note(1.0)
