"""Runs a command's coroutine and turns every RtlctlError into one line and its exit code.

The loop gets a daemon-thread default executor: MAVSDK 4 runs blocking C calls there, and a call
still waiting when the process ends must not keep the interpreter alive (mavsdk4-notes.md,
pitfall 1).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import queue
import sys
import threading
from collections.abc import Awaitable, Callable, Iterable
from typing import Any, NoReturn, TypeVar

import typer

from rtlctl.errors import ExitCode, RtlctlError

T = TypeVar("T")


class DaemonExecutor(concurrent.futures.Executor):
    """Runs each call on a daemon thread from a small growing pool.

    Daemon threads never block interpreter exit, and the pool grows instead of queueing, so a
    burst of slow (un-acked) MAVSDK calls cannot starve the others (mavsdk4-notes.md pitfall 2).
    """

    def __init__(self, max_threads: int = 64) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._idle = 0
        self._threads = 0
        self._max_threads = max_threads
        self._shutdown = False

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
            if self._shutdown:
                raise RuntimeError("executor is shut down")
            if self._idle == 0 and self._threads < self._max_threads:
                self._threads += 1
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
        # Never waits: a MAVSDK call still blocked in C must not hold up exit.
        with self._lock:
            self._shutdown = True
            threads = self._threads
        for _ in range(threads):
            self._jobs.put(None)


def new_loop() -> asyncio.AbstractEventLoop:
    loop = asyncio.new_event_loop()
    loop.set_default_executor(DaemonExecutor())
    return loop


def run_async(coro_factory: Callable[[], Awaitable[T]]) -> T:
    """Run on a fresh loop with the daemon executor; shut down without waiting on MAVSDK."""
    loop = new_loop()
    try:
        return loop.run_until_complete(_as_coroutine(coro_factory))
    finally:
        _cancel_all(loop)
        loop.close()


async def _as_coroutine(coro_factory: Callable[[], Awaitable[T]]) -> T:
    return await coro_factory()


def _cancel_all(loop: asyncio.AbstractEventLoop) -> None:
    pending = [t for t in asyncio.all_tasks(loop) if not t.done()]
    for task in pending:
        task.cancel()
    if pending:
        loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))


def fail(message: str, code: ExitCode) -> NoReturn:
    typer.echo(f"rtlctl: {message}", err=True)
    raise typer.Exit(int(code))


def run_command(
    coro_factory: Callable[[], Awaitable[int | None]],
    *,
    interrupted_message: str = "interrupted; nothing was sent to the vehicle.",
) -> NoReturn:
    """Run a command body; map errors to one line on stderr and the documented exit code."""
    try:
        code = run_async(coro_factory)
    except RtlctlError as exc:
        fail(exc.message, exc.exit_code)
    except KeyboardInterrupt:
        fail(interrupted_message, ExitCode.INTERRUPTED)
    raise typer.Exit(int(code or 0))


def echo_lines(lines: Iterable[str]) -> None:
    for line in lines:
        sys.stdout.write(line + "\n")
    sys.stdout.flush()
