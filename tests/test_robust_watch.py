"""Issue 20 §3: the watch survives its own outputs.

A --record file on a full disk (RLIMIT_FSIZE: the kernel's EFBIG is a full disk to the writer,
portable and without root), a --record file removed mid-flight, stdout closed or a pipe whose
reader has gone: the monitor and the vehicle's Return go on to touchdown, recording's stop is
said once, and the exit code says what was lost (10: returned, record incomplete; 74: stdout
lost; 0: a broken pipe, the reader had read enough).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REPO, SimFactory, SimProcess, wait_until

pytestmark = [pytest.mark.flight, pytest.mark.timeout(300)]
START = (120.0, 30.0, 15.0)


def _return(sim: SimProcess, *extra: str, stdout: Any = subprocess.PIPE,
            preexec: Callable[[], None] | None = None, close_stdout: bool = False
            ) -> subprocess.Popen[str]:
    prefix: list[str] = [sys.executable, "-m", "rtlctl"]
    if close_stdout:
        prefix = [sys.executable, "-c",
                  "import os, sys; os.close(1); os.execv(sys.executable, "
                  "[sys.executable, '-m', 'rtlctl', *sys.argv[1:]])"]
        stdout = subprocess.DEVNULL
    return subprocess.Popen(
        [*prefix, "return", "--watch", "--yes", "--json", "--connect", sim.connect_url, *extra],
        cwd=str(REPO), env=dict(os.environ, PYTHONUNBUFFERED="1"), text=True,
        stdin=subprocess.DEVNULL, stdout=stdout, stderr=subprocess.PIPE, preexec_fn=preexec)


def _finish(proc: subprocess.Popen[str]) -> tuple[int, str]:
    try:
        _out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in err, err
    return proc.returncode, err


def _landed(sim: SimProcess) -> None:
    state = sim.state()
    assert state["landed"] and not state["armed"], state
    assert state["distance_to_home"] < 3.0, state


def _small_files() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))


def test_record_on_a_full_disk_goes_on_to_touchdown_exit_10(sim_factory: SimFactory,
                                                            tmp_path: Path) -> None:
    sim = sim_factory(vehicle="mc", start=START, speedup=15)
    record = tmp_path / "flight.csv"
    code, err = _finish(_return(sim, "--record", str(record), preexec=_small_files))
    assert code == 10, err
    assert err.count("recording stopped") == 1, err
    assert "incomplete" in err
    _landed(sim)
    assert record.stat().st_size <= 4096


def test_record_file_removed_mid_flight_goes_on_exit_10(sim_factory: SimFactory,
                                                        tmp_path: Path) -> None:
    sim = sim_factory(vehicle="mc", start=START, speedup=15)
    record = tmp_path / "flight.jsonl"
    proc = _return(sim, "--record", str(record))
    lines: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        lines.extend(proc.stdout)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    wait_until(lambda: record.exists() and record.stat().st_size > 0, 120, what="first rows")
    record.unlink()
    try:
        code = proc.wait(timeout=240)  # stdout is the reader thread's alone
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=10)
    assert proc.stderr is not None
    err = proc.stderr.read()
    proc.stderr.close()
    assert "Traceback" not in err, err
    assert code == 10, err
    assert "the file was removed" in err and "incomplete" in err, err
    assert err.count("recording stopped") <= 1, err
    assert '"event": "summary"' in "".join(lines) or '"event":"summary"' in "".join(lines)
    _landed(sim)


def test_watch_with_stdout_closed_goes_on_exit_74(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=START, speedup=15)
    code, err = _finish(_return(sim, close_stdout=True))
    assert code == 74, err
    assert "stdout is closed" in err
    _landed(sim)


def test_watch_into_a_broken_pipe_goes_on_exit_0(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=START, speedup=15)
    r, w = os.pipe()
    os.close(r)
    try:
        code, err = _finish(_return(sim, stdout=w))
    finally:
        os.close(w)
    assert code == 0, err
    _landed(sim)


def test_json_summary_states_the_exit_code_the_process_exits_with(sim_factory: SimFactory,
                                                                  tmp_path: Path) -> None:
    """The record stops (full disk): the process exits 10, and the JSON summary says 10 too,
    not the 0 of the return alone (a script reading the summary must see what $? says)."""
    sim = sim_factory(vehicle="mc", start=START, speedup=15)
    proc = _return(sim, "--record", str(tmp_path / "flight.csv"), preexec=_small_files)
    try:
        out, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in err, err
    summaries = [r for r in map(json.loads, out.splitlines()) if r.get("event") == "summary"]
    assert len(summaries) == 1, out
    assert proc.returncode == 10, err
    assert summaries[0]["exit_code"] == proc.returncode, summaries[0]
    assert "incomplete" in summaries[0]["result"], summaries[0]
    _landed(sim)
