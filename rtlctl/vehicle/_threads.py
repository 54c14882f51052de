"""Blocking MAVSDK calls on daemon threads, so a call still waiting can never hold the process.

MAVSDK 4's blocking C calls never return once `destroy()` has run (mavsdk4-notes.md pitfall 1,
re-measured here: a `return_to_launch()` waiting for its ack stays blocked forever). Python joins
non-daemon pool threads at exit, so one such call would hang `rtlctl` after Ctrl-C. Every call
therefore runs on a daemon thread from a pool that grows instead of queueing: nothing waits
behind a slow call (pitfall 2), and an abandoned call simply dies with the process.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import queue
import threading
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


class DaemonThreadExecutor(concurrent.futures.ThreadPoolExecutor):
    """Runs each call on a daemon thread from a small growing pool.

    (Subclasses ThreadPoolExecutor only because loop.set_default_executor() insists on one;
    nothing of the stdlib pool is used.)

    Daemon threads never block interpreter exit, and the pool grows instead of queueing, so a
    burst of slow (un-acked) MAVSDK calls cannot starve the others (mavsdk4-notes.md pitfall 2).
    """

    def __init__(self, max_threads: int = 64) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._idle = 0
        self._n_threads = 0
        self._max_threads = max_threads

    def submit(
        self, fn: Callable[..., T], /, *args: Any, **kwargs: Any
    ) -> concurrent.futures.Future[T]:
        future: concurrent.futures.Future[T] = concurrent.futures.Future()

        def job() -> None:
            if not future.set_running_or_notify_cancel():
                return
            try:
                future.set_result(fn(*args, **kwargs))
            except BaseException as exc:
                future.set_exception(exc)

        with self._lock:
            if self._idle == 0 and self._n_threads < self._max_threads:
                self._n_threads += 1
                threading.Thread(target=self._work, name="rtlctl-io", daemon=True).start()
            else:
                self._idle -= 1 if self._idle else 0
        self._jobs.put(job)
        return future

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            job()
            with self._lock:
                self._idle += 1

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Never waits, never closes: one process-wide executor outlives every loop that
        borrowed it (asyncio shuts a loop's default executor down when the loop closes), and a
        MAVSDK call still blocked in C must not hold up exit."""


_EXECUTOR = DaemonThreadExecutor()


THREADS_PER_VEHICLE = 8  # blocking MAVSDK calls one vehicle's workflow may have in flight


def reserve_threads(n_vehicles: int) -> None:
    """Let the pool grow to serve `n_vehicles` at once (a fleet's concurrent uploads), so no
    vehicle's calls queue behind another's (mavsdk4-notes.md pitfall 2)."""
    with _EXECUTOR._lock:
        _EXECUTOR._max_threads = max(_EXECUTOR._max_threads, THREADS_PER_VEHICLE * n_vehicles)


def install_default_executor(loop: asyncio.AbstractEventLoop) -> None:
    """Give the loop a daemon executor unless its owner already chose one (rtlctl's runner does)."""
    if getattr(loop, "_default_executor", None) is None:
        loop.set_default_executor(_EXECUTOR)


async def call_blocking(fn: Callable[..., T], *args: Any) -> T:
    """Run a blocking MAVSDK call off the loop; cancelling abandons the call, never waits on it."""
    loop = asyncio.get_running_loop()
    return await loop.run_in_executor(_EXECUTOR, fn, *args)
