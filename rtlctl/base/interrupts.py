"""Ctrl-C as an event on the running loop instead of an exception raised anywhere.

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

# One Ctrl-C event per loop, shared by the workflows running on it (a fleet).
_SHARED_INTERRUPT: dict[asyncio.AbstractEventLoop, _Shared] = {}
# The SIGINT handlers installed on each loop, innermost last.
_HANDLERS: dict[asyncio.AbstractEventLoop, list[Callable[[], None]]] = {}


class _Shared:
    def __init__(self) -> None:
        self.event = asyncio.Event()
        self.users = 0
        self.installed = False


def _push(loop: asyncio.AbstractEventLoop, handler: Callable[[], None]) -> bool:
    """Install `handler` for SIGINT on `loop`; False where only the main thread could."""
    try:
        loop.add_signal_handler(signal.SIGINT, handler)
    except (NotImplementedError, RuntimeError, ValueError):
        return False
    _HANDLERS.setdefault(loop, []).append(handler)
    return True


def _pop(loop: asyncio.AbstractEventLoop) -> None:
    """Back to the handler installed before, or to Python's own KeyboardInterrupt."""
    stack = _HANDLERS.get(loop, [])
    if stack:
        stack.pop()
    if stack:
        loop.add_signal_handler(signal.SIGINT, stack[-1])
        return
    _HANDLERS.pop(loop, None)
    with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
        loop.remove_signal_handler(signal.SIGINT)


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
