"""The sitl suite: rtlctl, as a process, against real PX4 and ArduCopter SITL (docs/sitl.md).

Only `-m sitl` (or any -m naming sitl) runs these tests; the README's test command deselects
them, so a clone without ../shared/sitl needs nothing more. Inside the suite a missing SITL
build is a failure, never a skip.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.sitl.autopilots import REPO, Autopilot, sitl_dir, start_arducopter, start_px4
from tests.sitl.gcs import Gcs

SITL_ROOT = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Deselect the sitl tests unless the -m expression names sitl."""
    if "sitl" in (config.option.markexpr or ""):
        return
    keep: list[pytest.Item] = []
    drop: list[pytest.Item] = []
    for item in items:
        (drop if item.get_closest_marker("sitl") else keep).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep


@pytest.fixture(scope="session")
def sitl_work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder for this worker's autopilot logs (and a relinked PX4 tree when needed)."""
    if not sitl_dir().is_dir() and not (os.environ.get("RTLCTL_PX4_START")
                                        and os.environ.get("RTLCTL_ARDUCOPTER_START")):
        pytest.fail(f"the SITL builds are missing: no folder {sitl_dir()} (set RTLCTL_SITL_DIR, "
                    "or RTLCTL_PX4_START and RTLCTL_ARDUCOPTER_START; docs/sitl.md)",
                    pytrace=False)
    return tmp_path_factory.mktemp("sitl")


class Autopilots:
    """Starts autopilots for one test and stops every one of them afterwards."""

    def __init__(self, work: Path) -> None:
        self.work = work
        self.started: list[Autopilot] = []
        self.gcss: list[Gcs] = []

    def px4(self, model: str = "quadx", speed: float = 1.0,
            params: dict[str, float] | None = None, api_port: int | None = None) -> Autopilot:
        ap = start_px4(self.work, model, speed, params, api_port)
        self.started.append(ap)
        return ap

    def arducopter(self, speedup: float = 3.0) -> Autopilot:
        ap = start_arducopter(self.work, speedup)
        self.started.append(ap)
        return ap

    def gcs(self, ap: Autopilot) -> Gcs:
        """The independent pymavlink ground station on the autopilot's other link."""
        g = Gcs(ap.gcs_port, ap.sysid)
        self.gcss.append(g)
        return g

    def close(self) -> None:
        for g in self.gcss:
            g.close()
        for ap in reversed(self.started):
            ap.stop()


@pytest.fixture
def autopilots(sitl_work: Path) -> Iterator[Autopilots]:
    aps = Autopilots(sitl_work)
    try:
        yield aps
    finally:
        aps.close()


def rtlctl_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RTLCTL_CONNECT")}
    env["PYTHONPATH"] = str(REPO)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def rtlctl(ap: Autopilot | str, *args: str, timeout_s: float = 120,
           cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """`python -m rtlctl ARGS --connect <the autopilot's API link>` to its end."""
    url = ap if isinstance(ap, str) else ap.connect
    return subprocess.run(
        [sys.executable, "-m", "rtlctl", *args, "--connect", url], capture_output=True,
        text=True, timeout=timeout_s, stdin=subprocess.DEVNULL, cwd=str(cwd or REPO),
        env=rtlctl_env())


def rtlctl_popen(ap: Autopilot | str, *args: str, cwd: Path | None = None) -> subprocess.Popen[str]:
    url = ap if isinstance(ap, str) else ap.connect
    return subprocess.Popen(
        [sys.executable, "-m", "rtlctl", *args, "--connect", url], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL, cwd=str(cwd or REPO),
        env=rtlctl_env())


def interrupt(proc: subprocess.Popen[str], timeout_s: float = 60) -> tuple[int, str, str]:
    """Ctrl-C as a terminal sends it; the exit code and output."""
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10)
    return proc.returncode, out, err


def explain(proc: subprocess.CompletedProcess[str], ap: Autopilot | None = None) -> str:
    tail = f"\nautopilot log:\n{ap.log_tail(15)}" if ap else ""
    return (f"exit {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\n"
            f"stderr:\n{proc.stderr[-3000:]}{tail}")


def wait_for(what: str, ok: Callable[[], object], timeout_s: float) -> object:
    deadline = time.monotonic() + timeout_s
    while True:
        value = ok()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.2)
