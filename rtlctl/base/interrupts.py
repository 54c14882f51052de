"""Ctrl-C (and SIGTERM, SIGHUP: base/stopsignals.py) as an event on the running loop instead
of an exception raised anywhere.

A KeyboardInterrupt raised in the middle of MAVSDK's callbacks or a parameter burst leaves no
way to say what was sent; with the event, the workflow decides when to stop (a watch ends with
its summary, an upload rolls back what it wrote) and says so in one truthful line.

Outside such a workflow a Ctrl-C cancels the command's task (`cancel_on_interrupt`): the
cancellation arrives at an `await`, never between two bytecodes, so no MAVSDK instance is left
half made or destroyed under a C call still running (that crashed the process: SIGSEGV).
The handlers nest per loop: a workflow's event replaces the cancel for its duration.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import Callable, Iterator
from typing import Any

from rtlctl.base import stopsignals

# One Ctrl-C event per loop, shared by the workflows running on it (a fleet).
_SHARED_INTERRUPT: dict[asyncio.AbstractEventLoop, _Shared] = {}
# The stop-signal handlers installed on each loop, innermost last.
_HANDLERS: dict[asyncio.AbstractEventLoop, list[Callable[[], None]]] = {}
# What each signal did before a loop took it (asyncio's remove leaves SIG_DFL: a SIGTERM after
# the loop would kill the process instead of ending it as a Ctrl-C does).
_BEFORE: dict[asyncio.AbstractEventLoop, dict[signal.Signals, Any]] = {}


class _Shared:
    def __init__(self) -> None:
        self.event = asyncio.Event()
        self.users = 0
        self.installed = False


def _install(loop: asyncio.AbstractEventLoop, handler: Callable[[], None]) -> bool:
    """SIGINT, SIGTERM and SIGHUP (stopsignals.handled) all call `handler`, noting which."""
    def on(sig: signal.Signals) -> None:
        stopsignals.note(sig)
        handler()

    installed = False
    for sig in stopsignals.handled():
        try:
            loop.add_signal_handler(sig, on, sig)
        except (NotImplementedError, RuntimeError, ValueError):
            continue
        installed = True
    return installed


def _push(loop: asyncio.AbstractEventLoop, handler: Callable[[], None]) -> bool:
    """Install `handler` for the stop signals on `loop`; False where only the main thread could."""
    if loop not in _HANDLERS:
        with contextlib.suppress(ValueError):
            _BEFORE[loop] = {s: signal.getsignal(s) for s in stopsignals.handled()}
    if not _install(loop, handler):
        _BEFORE.pop(loop, None)
        return False
    _HANDLERS.setdefault(loop, []).append(handler)
    return True


def _pop(loop: asyncio.AbstractEventLoop) -> None:
    """Back to the handler installed before, or to what the process did before the loop."""
    stack = _HANDLERS.get(loop, [])
    if stack:
        stack.pop()
    if stack:
        _install(loop, stack[-1])
        return
    _HANDLERS.pop(loop, None)
    before = _BEFORE.pop(loop, {})
    for sig in stopsignals.handled():
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            loop.remove_signal_handler(sig)
        if sig is not signal.SIGINT and before.get(sig) is not None:
            with contextlib.suppress(OSError, RuntimeError, ValueError, TypeError):
                signal.signal(sig, before[sig])


@contextlib.contextmanager
def cancel_on_interrupt(
    loop: asyncio.AbstractEventLoop, task: asyncio.Task[object]
) -> Iterator[list[bool]]:
    """Ctrl-C cancels `task`; the yielded list holds True once that happened."""
    interrupted: list[bool] = []

    def cancel() -> None:
        interrupted.append(True)
        task.cancel()

    installed = _push(loop, cancel)
    if stopsignals.received() is not None:
        cancel()  # it came before the loop took the signals, and its KeyboardInterrupt was lost
    try:
        yield interrupted
    finally:
        if installed:
            _pop(loop)


@contextlib.contextmanager
def interrupt_event() -> Iterator[asyncio.Event]:
    """Ctrl-C sets an event instead of raising, so watching ends with a summary and exit 130.

    Only possible on the main thread's loop; elsewhere KeyboardInterrupt keeps its usual path
    (run_command turns it into exit 130 with the same message). Workflows running side by side
    on one loop (a fleet) share one event: one Ctrl-C stops every one of them.
    """
    loop = asyncio.get_running_loop()
    shared = _SHARED_INTERRUPT.get(loop)
    if shared is None:
        shared = _SHARED_INTERRUPT[loop] = _Shared()
        shared.installed = _push(loop, shared.event.set)
    shared.users += 1
    try:
        yield shared.event
    finally:
        shared.users -= 1
        if shared.users <= 0:
            _SHARED_INTERRUPT.pop(loop, None)
            if shared.installed:
                _pop(loop)
