"""Real autopilots (PX4 SIH and ArduCopter SITL from ../shared/sitl) started and stopped for
one test: free ports, a free INSTANCE held by a lock file for as long as the autopilot runs
(safe across xdist workers and other test runs on the machine), every start stopped.

Where the start scripts are (docs/sitl.md):
- RTLCTL_PX4_START: a PX4 start script taking MODEL (quadx|airplane|standard_vtol) and the
  environment of ../shared/sitl/px4/start.sh (INSTANCE, PX4_GCS_PORT, PX4_API_PORT,
  PX4_SIM_SPEED_FACTOR, PX4_PARAM_<NAME>); default RTLCTL_SITL_DIR/px4/start.sh.
- RTLCTL_ARDUCOPTER_START: an ArduCopter start script with the environment of
  ../shared/sitl/arducopter/start.sh (INSTANCE, GCS_PORT, API_PORT, SPEEDUP); default
  RTLCTL_SITL_DIR/arducopter/start.sh.
- RTLCTL_SITL_DIR: the folder holding both; default ../shared/sitl beside the repository.
A start script that is missing is a test failure, never a skip.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import pytest

from tests.ports import bindable, free_udp_port

REPO = Path(__file__).resolve().parents[2]
LOCK_DIR = Path(tempfile.gettempdir()) / "rtlctl-sitl-instances"
BOOT_TIMEOUT_S = 120


def sitl_dir() -> Path:
    """../shared/sitl beside the repository (or RTLCTL_SITL_DIR)."""
    return Path(os.environ.get("RTLCTL_SITL_DIR") or REPO.parent / "shared" / "sitl")


def _start_script(env_name: str, default: Path) -> Path:
    path = Path(os.environ[env_name]) if os.environ.get(env_name) else default
    if not path.is_file():
        pytest.fail(
            f"no autopilot start script at {path}: the sitl suite needs the real SITL builds "
            f"(../shared/sitl beside the repository, or set RTLCTL_SITL_DIR or {env_name}; "
            "docs/sitl.md)",
            pytrace=False,
        )
    return path


def px4_start_script(work_dir: Path) -> Path:
    """The PX4 start script; a copy whose bin/px4-* aliases are links again when the tree's
    aliases lost their symlinks (a copy of PX4's build where `bin/px4-param` is a text file
    holding "px4": the rcS then cannot run a single command)."""
    script = _start_script("RTLCTL_PX4_START", sitl_dir() / "px4" / "start.sh")
    tree = script.parent
    alias = tree / "bin" / "px4-param"
    if not alias.is_file() or alias.is_symlink() or os.access(alias, os.X_OK):
        return script
    fixed = work_dir / "px4"
    with _lock_file(work_dir / "px4-tree.lock"):
        if not (fixed / "start.sh").exists():
            _relink_px4_tree(tree, fixed)
    return fixed / "start.sh"


def _relink_px4_tree(tree: Path, fixed: Path) -> None:
    tmp = fixed.with_name(fixed.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "bin").mkdir(parents=True)
    (tmp / "etc").symlink_to(tree / "etc")
    shutil.copy2(tree / "start.sh", tmp / "start.sh")
    for f in (tree / "bin").iterdir():
        if f.name.startswith("px4-") and f.stat().st_size < 16 and f.read_text().strip() == "px4":
            (tmp / "bin" / f.name).symlink_to("px4")
        else:
            shutil.copy2(f, tmp / "bin" / f.name)
    tmp.rename(fixed)


def arducopter_start_script() -> Path:
    return _start_script("RTLCTL_ARDUCOPTER_START", sitl_dir() / "arducopter" / "start.sh")


@contextlib.contextmanager
def _lock_file(path: Path) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _ports_free(ports: list[int]) -> bool:
    return all(bindable(port, "0.0.0.0") for port in ports)


def _own_ports(kind: str, n: int) -> list[int]:
    """The autopilot's own local ports for INSTANCE n (sitl/README.md)."""
    if kind == "px4":
        return [18570 + n, 14580 + n, 14280 + n, 13030 + n, 19450 + n]
    return [5501 + 10 * n, 9002 + 10 * n, 9003 + 10 * n]


def claim_instance(kind: str, deadline_s: float = 600) -> tuple[int, IO[str]]:
    """A free INSTANCE 0..9: its lock held (the open file) and its own ports free now. Counts
    down from 9, away from the default 0 that a hand-started SITL uses."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        for n in range(9, -1, -1):
            f = open(LOCK_DIR / f"{n}.lock", "w")  # noqa: SIM115 - held while the autopilot runs
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            if _ports_free(_own_ports(kind, n)):
                return n, f
            f.close()
        time.sleep(1)
    raise AssertionError("no free SITL INSTANCE (0..9) within 10 minutes")


@dataclass
class Autopilot:
    """One running autopilot. rtlctl talks on `api_port` (PX4's onboard link, ArduCopter's
    SERIAL1); the independent pymavlink checks listen on `gcs_port` (the other link)."""

    kind: str  # "px4" | "arducopter"
    model: str
    instance: int
    sysid: int
    api_port: int
    gcs_port: int
    speed: float
    pid: int
    log: Path
    _lock: IO[str] | None = field(default=None, repr=False)

    @property
    def connect(self) -> str:
        return f"udpin://127.0.0.1:{self.api_port}"

    def alive(self) -> bool:
        try:
            state = Path(f"/proc/{self.pid}/status").read_text()
        except OSError:
            return False
        return "\nState:\tZ" not in state

    def stop(self) -> None:
        """kill -INT, wait, then kill -KILL; the INSTANCE is free again afterwards."""
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGINT)
            deadline = time.monotonic() + 15
            while self.alive() and time.monotonic() < deadline:
                time.sleep(0.1)
            if self.alive():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                deadline = time.monotonic() + 5
                while self.alive() and time.monotonic() < deadline:
                    time.sleep(0.1)
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def log_tail(self, n: int = 40) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def _run_start(script: Path, args: list[str], env: dict[str, str], ap: Autopilot) -> int:
    try:
        proc = subprocess.run(
            [str(script), *args], env=env, capture_output=True, text=True,
            timeout=BOOT_TIMEOUT_S + 30, stdin=subprocess.DEVNULL, cwd=tempfile.gettempdir(),
        )
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"{script} {' '.join(args)} did not return: {exc}") from None
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines or not lines[-1].strip().isdigit():
        raise AssertionError(
            f"{script} {' '.join(args)} failed (exit {proc.returncode}): {proc.stderr.strip()}"
            f"\n{ap.log_tail()}"
        )
    return int(lines[-1])


def start_px4(
    work_dir: Path, model: str = "quadx", speed: float = 1.0,
    params: dict[str, float] | None = None, api_port: int | None = None,
) -> Autopilot:
    script = px4_start_script(work_dir)
    n, lock = claim_instance("px4")
    ap = Autopilot("px4", model, n, n + 1, api_port or free_udp_port(), free_udp_port(), speed,
                   0, work_dir / f"px4-{model}-i{n}-{time.monotonic_ns()}.log", lock)
    env = dict(os.environ, INSTANCE=str(n), PX4_GCS_PORT=str(ap.gcs_port),
               PX4_API_PORT=str(ap.api_port), PX4_SIM_SPEED_FACTOR=f"{speed:g}",
               LOG=str(ap.log), BOOT_TIMEOUT=str(BOOT_TIMEOUT_S))
    for name, value in (params or {}).items():
        env[f"PX4_PARAM_{name}"] = f"{value:g}"
    try:
        ap.pid = _run_start(script, [model], env, ap)
    except BaseException:
        lock.close()
        raise
    return ap


def start_arducopter(work_dir: Path, speedup: float = 3.0) -> Autopilot:
    script = arducopter_start_script()
    n, lock = claim_instance("arducopter")
    ap = Autopilot("arducopter", "quad", n, 1, free_udp_port(), free_udp_port(), speedup, 0,
                   work_dir / f"arducopter-i{n}-{time.monotonic_ns()}.log", lock)
    env = dict(os.environ, INSTANCE=str(n), GCS_PORT=str(ap.gcs_port),
               API_PORT=str(ap.api_port), SPEEDUP=f"{speedup:g}", LOG=str(ap.log))
    try:
        ap.pid = _run_start(script, [], env, ap)
    except BaseException:
        lock.close()
        raise
    return ap
