"""The sitl suite's rules, checked in the fast suite: the README's test command never runs it,
and inside it a missing SITL build is a failure, never a skip (docs/sitl.md)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.conftest import REPO

pytestmark = pytest.mark.timeout(120)


def _pytest(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                          cwd=str(REPO), capture_output=True, text=True, timeout=100,
                          env=env, stdin=subprocess.DEVNULL)


def test_the_default_run_deselects_the_sitl_tests() -> None:
    proc = _pytest("-q", "--collect-only", "tests/sitl")
    assert "test_sitl_" not in proc.stdout.replace("tests/sitl/test_sitl_", ""), proc.stdout
    assert "deselected" in proc.stdout, proc.stdout


def test_a_missing_sitl_build_fails_the_sitl_suite(tmp_path: object) -> None:
    env = {k: v for k, v in os.environ.items()
           if k not in ("RTLCTL_PX4_START", "RTLCTL_ARDUCOPTER_START")}
    env["RTLCTL_SITL_DIR"] = str(REPO / "no-such-sitl-folder")
    proc = _pytest("-q", "-m", "sitl", "tests/sitl/test_sitl_builds.py",
                   "tests/sitl/test_sitl_params.py::test_px4_set_params_exact_on_the_other_link",
                   env=env)
    assert proc.returncode == 1, proc.stdout
    assert "skipped" not in proc.stdout and "no-such-sitl-folder" in proc.stdout, proc.stdout
