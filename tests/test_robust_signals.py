"""Issue 20 §4 for SIGTERM (`kill`) and SIGHUP (terminal closed): handled exactly as Ctrl-C.

Each runs the real `python -m rtlctl` process and sends it the real signal at a point the test
knows it has reached (a sim hook holding a write, the watch's first sample, the bound port):
a set-params rolls back and says so in one line, a watch ends with its summary while the
vehicle goes on returning, waiting for a silent vehicle ends with one line; the exit code is
128 + the signal (143, 129), and never a traceback.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Sequence

import pytest

from tests.conftest import REPO, SimFactory, wait_until
from tests.ports import bindable, free_udp_port

pytestmark = pytest.mark.timeout(300)


def _signals_at_default() -> None:
    """As a foreground job of a login shell gets them (not ignored as under `nohup`)."""
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(sig, signal.SIG_DFL)


def _start(args: Sequence[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "rtlctl", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL, cwd=str(REPO), text=True, preexec_fn=_signals_at_default,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _stopped(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def test_sighup_during_return_watch_ends_with_the_summary_exit_129(
    sim_factory: SimFactory,
) -> None:
    """The terminal closes while the vehicle returns: the watch ends with its summary (JSON,
    exit_code 129), and the vehicle goes on returning on its own."""
    sim = sim_factory(vehicle="mc", start=(120.0, 30.0, 15.0), speedup=2)
    proc = _start(["return", "--watch", "--yes", "--json", "--connect", sim.connect_url])
    lines: list[str] = []
    sampling = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("{") and json.loads(line).get("event") == "start":
                sampling.set()  # the watch loop has begun (its Ctrl-C event is in place)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert sampling.wait(120), lines
        proc.send_signal(signal.SIGHUP)
        code = proc.wait(timeout=120)
    finally:
        _stopped(proc)
    reader.join(timeout=10)
    assert proc.stderr is not None
    err = proc.stderr.read()
    proc.stderr.close()
    assert "Traceback" not in err, err
    assert code == 129, err
    summaries = [json.loads(x) for x in lines if '"summary"' in x]
    assert len(summaries) == 1, lines[-5:]
    assert summaries[0]["exit_code"] == 129 and "SIGHUP" in summaries[0]["result"], summaries
    state = sim.state()  # rtlctl told it nothing: still returning, or landed by now
    assert state["landed"] or "RTL" in str(state["mode"]).upper(), state


def _bound(port: int) -> bool:
    """True once someone (the rtlctl under test) holds `port` on 127.0.0.1."""
    return not bindable(port)


def test_sigterm_while_waiting_for_a_silent_vehicle_is_one_line_exit_143() -> None:
    port = free_udp_port()
    proc = _start(["set-params", "--return-alt", "44", "--yes", "--timeout", "120",
                   "--connect", f"udpin://127.0.0.1:{port}"])
    try:
        wait_until(lambda: _bound(port) or proc.poll() is not None, 120, what="rtlctl listening")
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=120)
    finally:
        _stopped(proc)
    assert "Traceback" not in err, err
    assert proc.returncode == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0], err
    assert "nothing was written" in lines[0] or "nothing was sent" in lines[0], err


@pytest.mark.parametrize(("signame", "code"), [("SIGTERM", 143), ("SIGHUP", 129)])
@pytest.mark.parametrize("nth", [1, 30, 80, 120, 160])
def test_sigterm_or_sighup_while_starting_is_one_line(signame: str, code: int, nth: int) -> None:
    """The signal at the n-th import of the start-up (after rtlctl's first one installed the
    handlers; an audit hook sends it, so every run hits a known point): one line naming the
    signal, exit 128 + the signal, never a traceback."""
    from tests.test_robust_cli import _AT_IMPORT, PLAN

    script = _AT_IMPORT.replace("signal.SIGINT", f"signal.{signame}")
    proc = subprocess.run([sys.executable, "-c", script, str(nth), *PLAN], capture_output=True,
                          text=True, cwd=str(REPO), timeout=120, stdin=subprocess.DEVNULL,
                          preexec_fn=_signals_at_default)
    assert "Traceback" not in proc.stderr, proc.stderr
    if proc.returncode == 0:
        return  # start-up had fewer imports than that: nothing to interrupt
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and signame in lines[0] and "Ctrl-C" not in lines[0], proc.stderr


_LOST_IN_A_DESTRUCTOR = """
import os, runpy, signal, sys
from rtlctl.base import stopsignals

stopsignals.install()  # as rtlctl/__main__ does first


class Lost:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100000):  # the handler runs in here: Python ignores what it raises
            pass


Lost()
sys.argv[0] = "rtlctl"
runpy.run_module("rtlctl", run_name="__main__", alter_sys=True)
"""


def test_a_ctrl_c_python_ignored_in_a_destructor_still_stops_the_command() -> None:
    """A KeyboardInterrupt raised in a destructor or a weakref callback (the import system's
    module locks run one) is ignored by Python: a Ctrl-C landing there while rtlctl loaded was
    lost, and `status` waited out its --timeout (CI). It is noted, and the command stops
    before it starts: one line, exit 130, no "Exception ignored" traceback."""
    proc = subprocess.run(
        [sys.executable, "-c", _LOST_IN_A_DESTRUCTOR, "status", "--timeout", "60", "--connect",
         f"udpin://127.0.0.1:{free_udp_port()}"],
        capture_output=True, text=True, cwd=str(REPO), timeout=120, stdin=subprocess.DEVNULL)
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
    assert proc.returncode == 130, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtlctl: interrupted (Ctrl-C)"), proc.stderr
