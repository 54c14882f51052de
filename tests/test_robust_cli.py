"""Issue 20: nothing the terminal, a pipe, a disk or a signal does breaks a command.

Every case runs the real `python -m rtlctl` process: the streams it gets (not UTF-8, closed,
/dev/full, a pipe whose reader is gone) and the Ctrl-C it gets are the process's own, which an
in-process runner cannot give. Exit codes: 74 (EX_IOERR) when output is lost, 0 for a broken
pipe after the work (as `git log | head -1`), 130 with one truthful line for Ctrl-C.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import REPO, SimProcess
from tests.ports import free_udp_port

pytestmark = pytest.mark.timeout(240)

PLAN = ["plan", "--from", "150,0,20"]


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHONIOENCODING", "LC_"))}
    env.pop("PYTHONUTF8", None)
    env.update(extra)
    return env


def rtlctl(args: Sequence[str], *, env: dict[str, str] | None = None, stdout: Any = subprocess.PIPE,
           stdin: Any = subprocess.DEVNULL, timeout: float = 120,
           pass_fds: Sequence[int] = ()) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], stdout=stdout,
                          stderr=subprocess.PIPE, stdin=stdin, env=env or _env(), cwd=str(REPO),
                          timeout=timeout, pass_fds=tuple(pass_fds))


def closed_fd(fd: int, args: Sequence[str], **env: str) -> subprocess.CompletedProcess[bytes]:
    """Run with descriptor `fd` closed, as `>&-` (1), `<&-` (0) or `2>&-` (2) does."""
    script = (f"import os, sys; os.close({fd}); "
              "os.execv(sys.executable, [sys.executable, '-m', 'rtlctl', *sys.argv[1:]])")
    streams: dict[str, Any] = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE,
                               "stdin": subprocess.DEVNULL}
    return subprocess.run([sys.executable, "-c", script, *args], env=_env(**env),
                          cwd=str(REPO), timeout=120, **streams)


def no_traceback(proc: subprocess.CompletedProcess[bytes]) -> str:
    err = proc.stderr.decode(errors="replace")
    assert "Traceback" not in err, err
    assert "Exception ignored" not in err, err
    return err


@pytest.fixture
def dead_pipe() -> Iterator[int]:
    """The write end of a pipe whose reader has gone (`| true` after `true` exited)."""
    r, w = os.pipe()
    os.close(r)
    yield w
    os.close(w)


# ---------------------------------------------------------------- encodings


@pytest.mark.parametrize("env", [
    {"PYTHONIOENCODING": "ascii"},
    {"PYTHONIOENCODING": "latin-1"},
    {"LC_ALL": "C", "PYTHONUTF8": "0"},
], ids=["ascii", "latin-1", "C-locale"])
@pytest.mark.parametrize("args", [PLAN, ["--help"], ["sim", "--help"], [*PLAN, "--json"]],
                         ids=["plan", "help", "sim-help", "plan-json"])
def test_a_terminal_that_is_not_utf8_gets_ascii_fallbacks(env: dict[str, str],
                                                          args: list[str]) -> None:
    proc = rtlctl(args, env=_env(**env))
    no_traceback(proc)
    assert proc.returncode == 0
    text = proc.stdout.decode("latin-1")
    if env.get("PYTHONIOENCODING") != "latin-1":
        assert proc.stdout.isascii(), [c for c in text if ord(c) > 127][:5]
    assert "\ufffd" not in text and "?" * 3 not in text


def test_the_fallback_table_covers_what_rtlctl_prints() -> None:
    from rtlctl.cli.streams import FALLBACKS

    for symbol in "—≈→✓×≤":
        assert FALLBACKS[symbol].isascii()


# ---------------------------------------------------------------- lost output


@pytest.mark.parametrize("args", [PLAN, [*PLAN, "--json"], ["--help"], ["sim", "--help"]],
                         ids=["plan", "plan-json", "help", "sim-help"])
def test_stdout_on_a_full_disk_is_exit_74_with_one_line(args: list[str]) -> None:
    with open("/dev/full", "wb") as full:
        proc = rtlctl(args, stdout=full)
    err = no_traceback(proc)
    assert proc.returncode == 74, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("rtlctl: ") and "full disk" in lines[0], err


@pytest.mark.parametrize("args", [[*PLAN, "--json"], PLAN, ["--help"]],
                         ids=["json", "plan", "help"])
def test_stdout_closed_is_exit_74_not_a_silent_success(args: list[str]) -> None:
    proc = closed_fd(1, args)
    err = no_traceback(proc)
    assert proc.returncode == 74, err
    assert "stdout is closed" in err


def test_a_broken_pipe_after_the_work_is_exit_0(dead_pipe: int) -> None:
    proc = rtlctl(PLAN, stdout=dead_pipe)
    err = no_traceback(proc)
    assert proc.returncode == 0, err
    assert err.strip() == ""


def test_head_1_reads_the_first_line_and_the_command_exits_0() -> None:
    proc = subprocess.run(
        f"{sys.executable} -m rtlctl plan --from 150,0,20 | head -1; "
        "exit ${PIPESTATUS[0]}", shell=True, executable="/bin/bash", capture_output=True,
        cwd=str(REPO), env=_env(), timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.decode().startswith("Return plan")
    assert b"Traceback" not in proc.stderr


def test_stdin_closed_for_check_is_one_line(tmp_path: Path) -> None:
    proc = closed_fd(0, ["check", str(tmp_path / "missing.yaml")])
    err = no_traceback(proc)
    assert proc.returncode == 2
    assert err.startswith("rtlctl: ")


def test_stderr_closed_keeps_the_exit_code() -> None:
    proc = closed_fd(2, ["plan", "--from", "nonsense"])
    assert proc.returncode == 2
    assert proc.stdout == b""


# ---------------------------------------------------------------- set-params and lost output


def test_set_params_with_stdout_full_writes_nothing(sim: SimProcess) -> None:
    before = sim.param("RTL_RETURN_ALT")
    with open("/dev/full", "wb") as full:
        proc = rtlctl(["set-params", "--return-alt", str(before + 7), "--yes",
                       "--connect", sim.connect_url], stdout=full)
    err = no_traceback(proc)
    assert proc.returncode == 74, err
    assert "nothing was written" in err
    assert sim.param("RTL_RETURN_ALT") == before


def test_set_params_through_head_1_writes_and_exits_0(sim: SimProcess) -> None:
    before = sim.param("RTL_RETURN_ALT")
    proc = subprocess.run(
        f"{sys.executable} -m rtlctl set-params --return-alt {before + 5:g} --yes "
        f"--connect {sim.connect_url} | head -1; exit ${{PIPESTATUS[0]}}", shell=True,
        executable="/bin/bash", capture_output=True, cwd=str(REPO), env=_env(), timeout=120)
    assert b"Traceback" not in proc.stderr
    assert proc.returncode == 0, proc.stderr
    assert sim.param("RTL_RETURN_ALT") == before + 5


# ---------------------------------------------------------------- Ctrl-C


def _interrupt_when(proc: subprocess.Popen[bytes], sim: SimProcess, regex: str,
                    since: int) -> None:
    sim.wait_for(regex, 90, since=since)
    proc.send_signal(signal.SIGINT)


def _start(args: Sequence[str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "rtlctl", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, cwd=str(REPO),
                            env=_env())


@pytest.mark.parametrize(("signum", "code", "word"), [
    (signal.SIGINT, 130, "Ctrl-C"), (signal.SIGTERM, 143, "SIGTERM")])
def test_ctrl_c_between_two_writes_rolls_back_both(
        sim: SimProcess, signum: signal.Signals, code: int, word: str) -> None:
    """The first value is applied and echoed, the second PARAM_SET is held by the sim: a
    Ctrl-C (or a SIGTERM) then must put both back and say "rolled back 2 of 2" in one line
    naming the signal, with its own exit code."""
    old = {n: sim.param(n) for n in ("RTL_RETURN_ALT", "RTL_DESCEND_ALT")}
    sim.send("hold-next-param RTL_DESCEND_ALT")
    mark = sim.mark()
    proc = _start(["set-params", "--return-alt", f"{old['RTL_RETURN_ALT'] + 9:g}",
                   "--descend-alt", f"{old['RTL_DESCEND_ALT'] + 3:g}", "--yes",
                   "--connect", sim.connect_url])
    try:
        sim.wait_for(r"^param_hold RTL_DESCEND_ALT", 90, since=mark)
        written = [line for line in sim.log_lines()[mark:] if line.startswith("param_set")]
        assert any(line.startswith("param_set RTL_RETURN_ALT") for line in written), written
        proc.send_signal(signum)
        sim.wait_for(r"^param_hold queued RTL_RETURN_ALT", 60, since=mark)  # the rollback
        sim.send("release-params")
        _out, err_b = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = err_b.decode()
    assert "Traceback" not in err
    assert proc.returncode == code, err
    said = [line for line in err.splitlines() if "interrupted" in line]
    assert len(said) == 1 and "rolled back 2 of 2" in said[0] and word in said[0], err
    assert word == "Ctrl-C" or "Ctrl-C" not in said[0], err
    assert {n: sim.param(n) for n in old} == old


def test_ctrl_c_on_a_held_first_write_puts_it_back(sim: SimProcess) -> None:
    before = sim.param("RTL_RETURN_ALT")
    sim.send("hold-next-param RTL_RETURN_ALT")
    mark = sim.mark()
    proc = _start(["set-params", "--return-alt", f"{before + 4:g}", "--yes",
                   "--connect", sim.connect_url])
    try:
        sim.wait_for(r"^param_hold RTL_RETURN_ALT", 90, since=mark)
        proc.send_signal(signal.SIGINT)
        sim.wait_for(r"^param_hold queued RTL_RETURN_ALT", 60, since=mark)
        sim.send("release-params")
        _out, err_b = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = err_b.decode()
    assert "Traceback" not in err
    assert proc.returncode == 130, err
    assert "rolled back 1 of 1" in err, err
    assert sim.param("RTL_RETURN_ALT") == before


@pytest.mark.parametrize("delay_s", [0.2, 0.5, 2.0])
def test_ctrl_c_while_connecting_says_nothing_was_written(delay_s: float) -> None:
    from tests.ports import free_udp_port

    # The interpreter says when it is up (a SIGINT inside Python's own start-up, before any
    # rtlctl code, is the interpreter's to report); the delay then counts from there.
    started = ("import runpy, sys; sys.stderr.write('up\\n'); sys.stderr.flush(); "
               "sys.argv[0] = 'rtlctl'; runpy.run_module('rtlctl', run_name='__main__', "
               "alter_sys=True)")
    proc = subprocess.Popen(
        [sys.executable, "-c", started, "set-params", "--return-alt", "44", "--yes",
         "--timeout", "60", "--connect", f"udpin://127.0.0.1:{free_udp_port()}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
        cwd=str(REPO), env=_env())
    assert proc.stderr is not None
    assert proc.stderr.readline() == b"up\n"
    try:
        proc.wait(timeout=delay_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
    _out, err_b = proc.communicate(timeout=120)
    err = err_b.decode()
    assert "Traceback" not in err, err
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and ("nothing was written" in err or "nothing was sent" in err), err


_AT_IMPORT = """
import os, runpy, signal, sys
n = int(sys.argv.pop(1))
seen = [0]
def hook(event, args):
    if event == "import" and (seen[0] or args[0] == "rtlctl.cli"):  # run()'s first import
        seen[0] += 1
        if seen[0] == n:
            os.kill(os.getpid(), signal.SIGINT)
sys.addaudithook(hook)
sys.argv[0] = "rtlctl"
runpy.run_module("rtlctl", run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize("nth", [1, 3, 10, 30, 60, 120, 250, 500])
def test_ctrl_c_at_any_import_is_one_line_and_130(nth: int) -> None:
    """SIGINT at the n-th import of the start-up (an audit hook sends it, so every run hits
    a known point, not a moment a timer guessed): one line, exit 130, never a traceback."""
    proc = subprocess.run([sys.executable, "-c", _AT_IMPORT, str(nth), *PLAN],
                          capture_output=True, cwd=str(REPO), env=_env(), timeout=120)
    err = proc.stderr.decode()
    assert "Traceback" not in err, err
    if proc.returncode == 0:
        return  # start-up had fewer imports than that: nothing to interrupt
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtlctl: interrupted"), err


_AT_MODULE = """
import os, runpy, signal, sys
name = sys.argv.pop(1)
def hook(event, args):
    if event == "import" and args[0] == name:
        os.kill(os.getpid(), signal.SIGINT)
sys.addaudithook(hook)
sys.argv[0] = "rtlctl"
runpy.run_module("rtlctl", run_name="__main__", alter_sys=True)
"""


def test_ctrl_c_inside_mavsdks_own_import_is_one_line_and_130() -> None:
    """mavsdk's __init__ imports importlib.metadata inside `try: ... except
    PackageNotFoundError:`; a Ctrl-C landing in that import made the except clause fail with a
    NameError and printed a traceback (CI, set-params). set-params loads MAVSDK on the main
    thread, before its event loop runs."""
    proc = subprocess.run(
        [sys.executable, "-c", _AT_MODULE, "importlib.metadata", "set-params", "--return-alt",
         "44", "--yes", "--timeout", "30", "--connect",
         f"udpin://127.0.0.1:{free_udp_port()}"],
        capture_output=True, cwd=str(REPO), env=_env(), timeout=120)
    err = proc.stderr.decode()
    assert "Traceback" not in err, err
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtlctl: interrupted"), err


@pytest.mark.parametrize("args", [["status"], ["get-params"],
                                  ["set-params", "--return-alt", "61", "--dry-run"]],
                         ids=["status", "get-params", "dry-run"])
def test_read_only_commands_with_stdout_closed_are_74_not_0(sim: SimProcess,
                                                           args: list[str]) -> None:
    proc = closed_fd(1, [*args, "--connect", sim.connect_url])
    err = no_traceback(proc)
    assert proc.returncode == 74, err
    assert "stdout is closed" in err
    assert not [ln for ln in sim.log_lines() if ln.startswith("param_set")]


@pytest.mark.parametrize("command", ["check", "demo", "set-params", "get-params", "diff",
                                     "plan", "plot", "rally", "return", "watch", "sim",
                                     "status"])
def test_every_commands_help_on_a_full_disk_is_74(command: str) -> None:
    with open("/dev/full", "wb") as full:
        proc = rtlctl([command, "--help"], stdout=full)
    err = no_traceback(proc)
    assert proc.returncode == 74, err


def test_rally_set_with_stdout_full_writes_nothing(sim: SimProcess, tmp_path: Path) -> None:
    src = tmp_path / "field.yaml"
    src.write_text("points:\n  - {north_m: 120, east_m: -40, up_m: 25}\n")
    mark = sim.mark()
    with open("/dev/full", "wb") as full:
        proc = rtlctl(["rally", "set", str(src), "--yes", "-c", sim.connect_url], stdout=full)
    err = no_traceback(proc)
    assert proc.returncode == 74, err
    assert "nothing was written" in err
    assert not [ln for ln in sim.log_lines()[mark:]
                if ln.startswith(("mission_count", "mission_clear"))]
    assert json.loads(sim.send("rally"))["rally"] == []


@pytest.mark.parametrize("checklist", ["preflight.yaml", "post-config.yaml"])
def test_check_with_stdin_closed_runs_or_says_why(sim: SimProcess, checklist: str) -> None:
    path = REPO / "examples" / "checklists" / checklist
    proc = closed_fd(0, ["check", str(path), "--connect", sim.connect_url])
    err = no_traceback(proc)
    assert "AttributeError" not in err
    assert proc.returncode in (0, 1, 2, 4), err
    assert not [ln for ln in sim.log_lines() if ln.startswith("param_set")]
