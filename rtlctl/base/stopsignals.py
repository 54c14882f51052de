"""SIGTERM and SIGHUP stop a command exactly as Ctrl-C does, and the process says which came.

A closed terminal (SIGHUP) or a `kill` (SIGTERM) used to end the process where it stood: a
set-params between two writes, a watch without its summary. Now the three signals take one
path (base/interrupts.py: a cancel or an event on the loop; KeyboardInterrupt outside it), and
only the words and the exit code differ: 128 + the signal, as a shell reports a death by
signal (130 SIGINT, 143 SIGTERM, 129 SIGHUP). Only `signal` and `sys` are imported here:
`rtlctl/__main__` installs this before anything else loads.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from types import FrameType

from rtlctl.base.errors import ExitCode

# The signals that stop a command; SIGHUP is absent on Windows.
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
_NAMES: dict[int, str] = {int(signal.SIGINT): "Ctrl-C"}
_CODES: dict[int, ExitCode] = {int(signal.SIGINT): ExitCode.INTERRUPTED}
if hasattr(signal, "SIGTERM"):
    _NAMES[int(signal.SIGTERM)] = "SIGTERM"
    _CODES[int(signal.SIGTERM)] = ExitCode.TERMINATED
if hasattr(signal, "SIGHUP"):
    _NAMES[int(signal.SIGHUP)] = "SIGHUP"
    _CODES[int(signal.SIGHUP)] = ExitCode.HANGUP

# The first stop signal of this command (later ones change nothing: the first one stopped it).
_RECEIVED: list[int] = []
# Signals the process was started ignoring (`nohup`): they stay ignored.
_IGNORED: set[int] = set()


def note(signum: int) -> None:
    """Remember which signal stopped the command (the first one counts)."""
    if not _RECEIVED:
        _RECEIVED.append(int(signum))


def reset() -> None:
    """A new command (in-process runs): nothing stopped it yet."""
    _RECEIVED.clear()


def received() -> int | None:
    return _RECEIVED[0] if _RECEIVED else None


def code() -> ExitCode:
    """The exit code of the stop: 130 unless SIGTERM (143) or SIGHUP (129) did it."""
    signum = received()
    return ExitCode.INTERRUPTED if signum is None else _CODES.get(signum, ExitCode.INTERRUPTED)


def name() -> str:
    """What stopped the command, in the words of its messages: "Ctrl-C", "SIGTERM", "SIGHUP"."""
    signum = received()
    return "Ctrl-C" if signum is None else _NAMES.get(signum, "Ctrl-C")


def said(text: str) -> str:
    """A Ctrl-C line told truthfully for the signal that came: "(Ctrl-C)" -> "(SIGTERM)"."""
    return text.replace("Ctrl-C", name()) if name() != "Ctrl-C" else text


def is_stop(exit_code: int) -> bool:
    return exit_code in _CODES.values()


def handled() -> tuple[signal.Signals, ...]:
    """The stop signals rtlctl handles: all but those the process was started ignoring."""
    return tuple(s for s in STOP_SIGNALS if int(s) not in _IGNORED)


def _raise(signum: int, _frame: FrameType | None) -> None:
    note(signum)
    raise KeyboardInterrupt


def _quiet_lost_interrupt(info: sys.UnraisableHookArgs) -> None:
    """The KeyboardInterrupt Python could not raise (a destructor's) is not printed as a
    traceback: it was noted, and run_command stops the command with its one line."""
    if isinstance(info.exc_value, KeyboardInterrupt):
        return
    sys.__unraisablehook__(info)


def install() -> None:
    """Outside the loop (importing, parsing, exiting) SIGINT, SIGTERM and SIGHUP raise
    KeyboardInterrupt, so every Ctrl-C path covers them, and each is noted first: Python
    ignores an exception raised in a destructor or a weakref callback (the import system's
    module locks run one), so a Ctrl-C landing there was lost and the command went on — the
    note lets run_command stop it anyway (`received`). An ignored signal stays ignored."""
    sys.unraisablehook = _quiet_lost_interrupt
    for sig in STOP_SIGNALS:
        with contextlib.suppress(OSError, RuntimeError, ValueError):
            if signal.getsignal(sig) is signal.SIG_IGN:
                _IGNORED.add(int(sig))
                continue
            signal.signal(sig, _raise)

