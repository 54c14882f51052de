"""Shared test fixtures: free ports and `rtlctl sim` as a subprocess.

Every process a test starts is stopped by its fixture.

    def test_x(sim_factory):
        sim = sim_factory(vehicle="mc", start=(0, 0, 20), speedup=10)
        sim.connect_url                     # "udpin://127.0.0.1:<port>" for MAVSDK
        sim.send("state")                   # one reply line (JSON for state/stats)
        sim.state()["mode"]                 # parsed `state`
        sim.wait_for(r"^mode AUTO\\.RTL", 10)  # a log line (searched from `since`, default 0)
"""

from __future__ import annotations

import asyncio
import json
import os
import queue
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import pytest

from rtlctl.base.snapshot import Snapshot
from tests.ports import free_udp_port

if TYPE_CHECKING:
    from rtlctl.vehicle import Vehicle

T = TypeVar("T")

REPO = Path(__file__).resolve().parent.parent
_REPLY = re.compile(r"^(ok\b|error\b|param \S+ |\{)")


def wait_until(
    predicate: Callable[[], T], timeout_s: float = 10.0, interval_s: float = 0.05, what: str = ""
) -> T:
    """Poll until `predicate()` is truthy; return its value. Raises AssertionError on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what or predicate}")
        time.sleep(interval_s)


async def until_snapshot(
    vehicle: Vehicle, predicate: Callable[[Snapshot], bool], timeout_s: float = 15.0,
    what: str = "",
) -> Snapshot:
    """The first of the vehicle's snapshots (10 Hz) that satisfies `predicate`; AssertionError
    (with the last snapshot) if none does within `timeout_s`: every wait in a test ends."""
    deadline = time.monotonic() + timeout_s
    while True:
        snap: Snapshot = vehicle.snapshot()
        if predicate(snap):
            return snap
        if time.monotonic() > deadline:
            raise AssertionError(
                f"timed out after {timeout_s:g} s waiting for {what or predicate}; last: {snap}"
            )
        await asyncio.sleep(0.1)


class SimProcess:
    """`python -m rtlctl sim ...` with its stdin (control) and stdout (log) piped."""

    STARTUP = re.compile(r"^rtlctl sim: .*--connect (\S+)")

    def __init__(self, args: Sequence[str], gcs_ports: Sequence[int]) -> None:
        self.args = list(args)
        self.gcs_ports = list(gcs_ports)
        self.gcs_port = self.gcs_ports[0]
        self.connect_url = f"udpin://127.0.0.1:{self.gcs_port}"
        self._lines: list[str] = []
        self._cond = threading.Condition()
        self._replies: queue.Queue[str] = queue.Queue()
        self._send_lock = threading.Lock()
        self._stderr = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - lives as long as the process
        env = dict(os.environ)
        env["PYTHONUNBUFFERED"] = "1"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rtlctl", "sim", *self.args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
            cwd=str(REPO),
            env=env,
        )
        self._reader = threading.Thread(target=self._read, daemon=True, name="sim-stdout")
        self._reader.start()
        self.returncode: int | None = None

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.rstrip("\n")
            if _REPLY.match(line):
                self._replies.put(line)
            with self._cond:
                self._lines.append(line)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    # -- log ------------------------------------------------------------------------------
    def log_lines(self) -> list[str]:
        with self._cond:
            return list(self._lines)

    def mark(self) -> int:
        """Index to pass as `since` to wait only for lines logged from now on."""
        with self._cond:
            return len(self._lines)

    def wait_for(self, regex: str, timeout_s: float = 10.0, since: int = 0) -> str:
        """The first log line at index >= `since` matching `regex` (re.search)."""
        pattern = re.compile(regex)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            i = since
            while True:
                while i < len(self._lines):
                    if pattern.search(self._lines[i]):
                        return self._lines[i]
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and i >= len(self._lines)):
                    tail = "\n".join(self._lines[-15:])
                    raise AssertionError(
                        f"sim log never matched {regex!r} within {timeout_s:g} s; last lines:\n"
                        f"{tail}\nstderr:\n{self.stderr()}"
                    )
                self._cond.wait(min(left, 0.2))

    def stderr(self) -> str:
        try:
            self._stderr.seek(0)
            return self._stderr.read()[-4000:]
        except (OSError, ValueError):
            return ""

    # -- control --------------------------------------------------------------------------
    def send(self, line: str, timeout_s: float = 10.0) -> str:
        """Send one control line on stdin; return its one-line reply."""
        with self._send_lock:
            while not self._replies.empty():
                self._replies.get_nowait()
            assert self.proc.stdin is not None
            self.proc.stdin.write(line.rstrip("\n") + "\n")
            self.proc.stdin.flush()
            try:
                return self._replies.get(timeout=timeout_s)
            except queue.Empty:
                raise AssertionError(
                    f"sim gave no reply to {line!r} in {timeout_s:g} s; stderr:\n{self.stderr()}"
                ) from None

    def state(self) -> dict[str, Any]:
        return dict(json.loads(self.send("state")))

    def stats(self) -> dict[str, Any]:
        return dict(json.loads(self.send("stats")))

    def param(self, name: str) -> float:
        reply = self.send(f"param {name}")
        parts = reply.split()
        assert parts[0] == "param", reply
        return float(parts[2])

    # -- lifecycle ------------------------------------------------------------------------
    def wait_started(self, timeout_s: float = 15.0) -> None:
        self.wait_for(self.STARTUP.pattern, timeout_s)

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.returncode = self.proc.returncode
        for f in (self.proc.stdin,):
            try:
                if f is not None:
                    f.close()
            except OSError:
                pass
        self._reader.join(timeout=2)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self._stderr.close()
        return self.returncode


SimFactory = Callable[..., SimProcess]  # the sim_factory fixture: kwargs as sim_args


def sim_args(
    *,
    vehicle: str = "mc",
    start: tuple[float, float, float] | None = None,
    no_rtl: bool = False,
    no_gps: bool = False,
    speedup: float = 10.0,
    loss: float = 0.0,
    seed: int = 1,
    latency_ms: float = 0,
    px4_version: str = "1.16",
    params_file: str | Path | None = None,
    gcs_ports: Sequence[int] = (),
    sysid: int = 1,
    autopilot: str = "px4",
    extra_args: Sequence[str] = (),
) -> list[str]:
    args = ["--vehicle", vehicle, "--speedup", f"{speedup:g}", "--px4-version", px4_version]
    if autopilot != "px4":
        args += ["--autopilot", autopilot]
    if start is not None:
        args += ["--start", ",".join(f"{v:g}" for v in start)]
    if no_rtl:
        args.append("--no-rtl")
    if no_gps:
        args.append("--no-gps")
    if loss:
        args += ["--loss", f"{loss:g}", "--seed", str(seed)]
    if latency_ms:
        args += ["--latency", f"{latency_ms:g}"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for port in gcs_ports:
        args += ["--gcs-port", str(port)]
    if sysid != 1:
        args += ["--sysid", str(sysid)]
    return args + list(extra_args)


def start_sim(
    *, gcs_ports: Sequence[int] | None = None, **kwargs: Any
) -> SimProcess:
    ports = list(gcs_ports) if gcs_ports else [free_udp_port()]
    proc = SimProcess(sim_args(gcs_ports=ports, **kwargs), ports)
    try:
        proc.wait_started()
    except BaseException:
        proc.stop()
        raise
    return proc


@pytest.fixture(autouse=True)
def _sigint_as_a_shell_gives_it() -> Iterator[None]:
    """Every test starts with SIGINT at Python's own handler, so the programs it starts get
    SIGINT at its default, like a shell's foreground job. An ignored SIGINT is inherited across
    exec: anything in a worker that left it ignored (a simulator run in-process used to) made
    every later Ctrl-C test on that worker fail, two at once in one CI run."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield


@pytest.fixture
def sim_factory() -> Iterator[SimFactory]:
    """Start `rtlctl sim` subprocesses (kwargs as `sim_args`); all are stopped at teardown."""
    started: list[SimProcess] = []

    def factory(**kwargs: Any) -> SimProcess:
        proc = start_sim(**kwargs)
        started.append(proc)
        return proc

    yield factory
    for proc in reversed(started):
        proc.stop()


@pytest.fixture
def sim(sim_factory: SimFactory) -> SimProcess:
    """A default multicopter on the ground (speedup 10)."""
    return sim_factory()



# ---------------------------------------------------------------- fuzz counts (test_fuzz_inputs)


def pytest_configure(config: pytest.Config) -> None:
    """Where each (xdist worker) process leaves its fuzz counts; set before workers start."""
    if not hasattr(config, "workerinput") and "RTLCTL_FUZZ_COUNTS_DIR" not in os.environ:
        os.environ["RTLCTL_FUZZ_COUNTS_DIR"] = tempfile.mkdtemp(prefix="rtlctl-fuzz-")


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    folder = os.environ.get("RTLCTL_FUZZ_COUNTS_DIR")
    if not folder or hasattr(terminalreporter.config, "workerinput"):
        return
    total: dict[str, int] = {}
    for f in sorted(Path(folder).glob("*.json")):
        for key, n in json.loads(f.read_text()).items():
            total[key] = total.get(key, 0) + int(n)
        f.unlink()
    if not total:
        return
    kinds = ", ".join(f"{k[6:]} {n}" for k, n in sorted(total.items()) if k.startswith("cases."))
    terminalreporter.write_line(
        f"fuzz inputs: {total.get('cases', 0)} cases ({kinds}); "
        f"{total.get('tracebacks', 0)} tracebacks; "
        f"{total.get('writes_on_invalid', 0)} writes on invalid input; "
        f"{total.get('urls_accepted', 0)} generated URLs accepted (not connected to)"
    )
