"""Ctrl-C as an event on the running loop instead of an exception raised anywhere.

A KeyboardInterrupt raised in the middle of MAVSDK's callbacks or a parameter burst leaves no
way to say what was sent; with the event, the workflow decides when to stop (a watch ends with
its summary, an upload rolls back what it wrote) and says so in one truthful line.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from typing import Any

# One Ctrl-C event per loop, shared by the workflows running on it: [event, users, installed].
_SHARED_INTERRUPT: dict[asyncio.AbstractEventLoop, list[Any]] = {}


@contextlib.contextmanager
def interrupt_event() -> Any:
    """Ctrl-C sets an event instead of raising, so watching ends with a summary and exit 130.

    Only possible on the main thread's loop; elsewhere KeyboardInterrupt keeps its usual path
    (run_command turns it into exit 130 with the same message). Workflows running side by side
    on one loop (a fleet) share one event: one Ctrl-C stops every one of them.
    """
    loop = asyncio.get_running_loop()
    shared = _SHARED_INTERRUPT.get(loop)
    if shared is None:
        installed = False
        event = asyncio.Event()
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            loop.add_signal_handler(signal.SIGINT, event.set)
            installed = True
        shared = _SHARED_INTERRUPT[loop] = [event, 0, installed]
    shared[1] += 1
    try:
        yield shared[0]
    finally:
        shared[1] -= 1
        if shared[1] <= 0:
            _SHARED_INTERRUPT.pop(loop, None)
            if shared[2]:
                loop.remove_signal_handler(signal.SIGINT)
