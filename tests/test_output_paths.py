"""Issue 9 §1: an output path that cannot be written is exit 2 *before* anything is sent.

One simulated quad hovers 150 m out for the whole module; each command is run in-process with
an output path that is a folder (or otherwise unwritable) and must exit 2 with one line, and
the sim's log must show no command, no parameter write and no mode change afterwards.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from rtlctl.base.errors import UsageError
from rtlctl.base.outpaths import ensure_writable
from tests.cli_inproc import COMMAND_LOG, REPO, run_inproc
from tests.conftest import SimProcess, start_sim

PROFILE = str(REPO / "examples" / "profiles" / "default.yaml")
CHECKLIST = str(REPO / "examples" / "checklists" / "preflight.yaml")


@pytest.fixture(scope="module")
def hover() -> Iterator[SimProcess]:
    sim = start_sim(start=(150.0, 0.0, 20.0), speedup=1.0)
    try:
        sim.wait_for(r"^mode AUTO\.LOITER", 60)  # its own start-up line, not a command
        yield sim
    finally:
        sim.stop()


def _sent_since(sim: SimProcess, mark: int) -> list[str]:
    return [line for line in sim.log_lines()[mark:] if re.match(COMMAND_LOG, line)]


def _assert_exit2_nothing_sent(sim: SimProcess, args: list[str], needle: str) -> None:
    mark = sim.mark()
    run = run_inproc([*args, "--connect", sim.connect_url])
    assert run.code == 2, run
    assert run.is_one_line_error(), run
    assert needle in run.stderr, run.stderr
    assert _sent_since(sim, mark) == []


def test_return_record_into_a_folder_sends_nothing(hover: SimProcess, tmp_path: Path) -> None:
    (tmp_path / "d.csv").mkdir()
    _assert_exit2_nothing_sent(
        hover, ["return", "--watch", "--yes", "--record", str(tmp_path / "d.csv")], "is a directory"
    )
    assert hover.state()["mode"] != "AUTO.RTL"


def test_return_fallback_record_into_a_folder_sends_nothing(
    hover: SimProcess, tmp_path: Path
) -> None:
    (tmp_path / "d.jsonl").mkdir()
    _assert_exit2_nothing_sent(
        hover,
        ["return", "--watch", "--yes", "--fallback", "force", "--record",
         str(tmp_path / "d.jsonl")],
        "--record",
    )


def test_watch_record_into_a_missing_folder(hover: SimProcess, tmp_path: Path) -> None:
    _assert_exit2_nothing_sent(
        hover, ["watch", "--record", str(tmp_path / "no" / "w.csv")], "does not exist"
    )


def test_check_junit_into_a_folder(hover: SimProcess, tmp_path: Path) -> None:
    (tmp_path / "r.xml").mkdir()
    _assert_exit2_nothing_sent(
        hover, ["check", CHECKLIST, "--yes", "--junit", str(tmp_path / "r.xml")], "--junit"
    )


def test_get_params_output_into_a_folder(hover: SimProcess, tmp_path: Path) -> None:
    (tmp_path / "p.params").mkdir()
    _assert_exit2_nothing_sent(hover, ["get-params", "-o", str(tmp_path / "p.params")], "-o")


def test_get_params_output_name_too_long(hover: SimProcess, tmp_path: Path) -> None:
    _assert_exit2_nothing_sent(
        hover, ["get-params", "-o", str(tmp_path / ("p" * 300 + ".yaml"))], "too long"
    )


def test_demo_record_into_a_folder_starts_nothing(tmp_path: Path) -> None:
    (tmp_path / "d.csv").mkdir()
    run = run_inproc(["demo", "--record", str(tmp_path / "d.csv"), "--profile", PROFILE])
    assert run.code == 2 and run.is_one_line_error(), run
    assert "started" not in run.stdout  # the in-process simulator never started


def test_plot_output_into_a_folder_reads_and_draws_nothing(tmp_path: Path) -> None:
    rec = tmp_path / "r.csv"
    rec.write_text("t_s,alt_rel_m,north_m,east_m\n0,10,5,0\n")
    (tmp_path / "r.png").mkdir()
    run = run_inproc(["plot", str(rec), "-o", str(tmp_path / "r.png")])
    assert run.code == 2 and run.is_one_line_error(), run
    assert list((tmp_path / "r.png").iterdir()) == []


def test_field_check_with_an_unwritable_report_sends_nothing(
    hover: SimProcess, tmp_path: Path
) -> None:
    """examples/field-check.sh proves its report folder before set-params writes anything."""
    wrapper = tmp_path / "rtlctl"
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m rtlctl "$@"\n')
    wrapper.chmod(0o755)
    reports = tmp_path / "reports"
    (reports / "preflight.xml").mkdir(parents=True)
    mark = hover.mark()
    env = dict(os.environ, RTLCTL=str(wrapper), RTLCTL_REPORTS=str(reports),
               RTLCTL_CONNECT=hover.connect_url)
    proc = subprocess.run(
        ["bash", str(REPO / "examples" / "field-check.sh"), PROFILE, CHECKLIST],
        capture_output=True, text=True, timeout=60, env=env, cwd=str(REPO),
    )
    assert proc.returncode == 2, proc
    assert proc.stdout.startswith("NO-GO: cannot write"), proc.stdout
    assert _sent_since(hover, mark) == []
    assert sorted(p.name for p in reports.iterdir()) == ["preflight.xml"]  # no junk left


# ---------------------------------------------------------------- ensure_writable itself


def test_an_existing_file_is_proven_writable_without_a_byte_changed(tmp_path: Path) -> None:
    target = tmp_path / "flight.csv"
    target.write_text("old recording\n")
    before = target.stat()
    ensure_writable(target, "--record", "flight.csv")
    after = target.stat()
    assert target.read_text() == "old recording\n"
    assert (after.st_size, after.st_mtime_ns) == (before.st_size, before.st_mtime_ns)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.csv"]


def test_a_new_file_is_not_created_by_the_proof(tmp_path: Path) -> None:
    ensure_writable(tmp_path / "new.xml", "--junit", "report.xml")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("name", "needle"),
    [
        ("/dev/null", "not a regular file"),
        ("", "not a file name"),
        ("x\0y", "not a file name"),
    ],
)
def test_unusable_paths_name_the_problem(name: str, needle: str) -> None:
    with pytest.raises(UsageError, match=needle):
        ensure_writable(name, "-o", "field.params")
