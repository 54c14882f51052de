"""Ctrl-C in the middle of `rtlctl set-params` (against `rtlctl sim` with 300 ms one-way
latency, so the upload is in flight when it lands): the vehicle ends with every new value, and
rtlctl says so (exit 130), never half-written. The same against a real PX4:
tests/sitl/test_sitl_params.py."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.conftest import REPO, SimProcess

pytestmark = pytest.mark.timeout(120)
NEW = {"RTL_RETURN_ALT": 42.5, "RTL_DESCEND_ALT": 12.25, "RTL_LAND_DELAY": 3.5}


def test_ctrl_c_during_the_writes_finishes_the_upload_and_says_so(
        sim_factory: Callable[..., SimProcess], tmp_path: Path) -> None:
    sim = sim_factory(latency_ms=300)
    profile = tmp_path / "p.yaml"
    profile.write_text("params: {}\npx4:\n" + "".join(f"  {k}: {v:g}\n" for k, v in NEW.items()))
    mark = sim.mark()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "set-params", str(profile), "--yes", "--connect",
         sim.connect_url], cwd=str(REPO), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        sim.wait_for(r"^param_set RTL_", 60, since=mark)  # the first write reached the vehicle
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith("rtlctl: interrupted (Ctrl-C) while writing; rtlctl finished "
                                "the upload first: "), err
    assert "written and read back" in lines[-1] and "Traceback" not in err
    for name, value in NEW.items():
        assert sim.param(name) == pytest.approx(value), name


def test_ctrl_c_before_any_write_says_nothing_was_written(
        sim_factory: Callable[..., SimProcess], tmp_path: Path) -> None:
    sim = sim_factory(latency_ms=300)
    profile = tmp_path / "p.yaml"
    profile.write_text("params: {}\npx4:\n  RTL_RETURN_ALT: 42.5\n")
    mark = sim.mark()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "set-params", str(profile), "--yes", "--connect",
         sim.connect_url], cwd=str(REPO), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        sim.wait_for(r"REQUEST_MESSAGE|SET_MESSAGE_INTERVAL|request", 60, since=mark)
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    if not any(ln.startswith("param_set") for ln in sim.log_lines()[mark:]):
        assert err.strip().splitlines()[-1] in (
            "rtlctl: interrupted (Ctrl-C) before any write: nothing was written.",
            "rtlctl: interrupted (Ctrl-C)."), err
        assert sim.param("RTL_RETURN_ALT") != pytest.approx(42.5)
