"""Runs a command's coroutine and turns every RtlctlError into one line and its exit code.

The loop gets the adapter's daemon-thread default executor: MAVSDK 4 runs blocking C calls
there, and a call still waiting when the process ends must not keep the interpreter alive
(mavsdk4-notes.md, pitfall 1).
"""

from __future__ import annotations

import sys
from collections.abc import Awaitable, Callable, Iterable
from typing import TYPE_CHECKING, NoReturn, TypeVar

import typer

from rtlctl.base import stopsignals
from rtlctl.base.errors import ExitCode, RtlctlError
from rtlctl.base.signingkey import forget

if TYPE_CHECKING:
    import asyncio

T = TypeVar("T")


def new_loop() -> asyncio.AbstractEventLoop:
    import asyncio  # here, not at import: `rtlctl --help` needs no event loop

    from rtlctl.vehicle._threads import install_default_executor

    loop = asyncio.new_event_loop()
    install_default_executor(loop)
    return loop


def run_async(coro_factory: Callable[[], Awaitable[T]]) -> T:
    """Run on a fresh loop with the daemon executor; shut down without waiting on MAVSDK.

    A Ctrl-C (SIGTERM, SIGHUP) cancels the command's task (base/interrupts.py) and ends here as
    KeyboardInterrupt,
    after every `finally` on the way has closed what it opened.
    """
    import asyncio

    from rtlctl.base.interrupts import cancel_on_interrupt

    loop = new_loop()
    try:
        task = loop.create_task(_as_coroutine(coro_factory))
        with cancel_on_interrupt(loop, task) as interrupted:
            try:
                return loop.run_until_complete(task)
            except (asyncio.CancelledError, RtlctlError):
                if interrupted:
                    raise KeyboardInterrupt from None
                raise
            finally:
                _cancel_all(loop)
    finally:
        loop.close()


async def _as_coroutine(coro_factory: Callable[[], Awaitable[T]]) -> T:
    return await coro_factory()


def _cancel_all(loop: asyncio.AbstractEventLoop) -> None:
    import asyncio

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
    interrupted_message: str | Callable[[], str] = (
        "interrupted (Ctrl-C): rtlctl stopped; it sent nothing more."),
) -> NoReturn:
    """Run a command body; map errors to one line on stderr and the documented exit code.

    `interrupted_message`: the line for a Ctrl-C, or what tells it when it depends on how far
    the command got ("nothing was written" / "the change was complete before the interrupt").
    """
    REPORTED.append(True)  # whatever ends the body, it says so itself (main() need not)
    try:
        if stopsignals.received() is not None:
            # A stop signal came while rtlctl loaded and its KeyboardInterrupt was lost (Python
            # ignores one raised in a destructor): the command stops before it starts.
            raise KeyboardInterrupt
        code = run_async(coro_factory)
    except RtlctlError as exc:
        fail(exc.message, exc.exit_code)
    except KeyboardInterrupt:
        message = interrupted_message if isinstance(interrupted_message, str) else (
            interrupted_message())
        fail(stopsignals.said(message), stopsignals.code())  # SIGTERM: 143, SIGHUP: 129
    finally:
        forget()  # the key given to this command must not outlive it (in-process runs)
        stopsignals.reset()  # the next command (in-process runs) starts with none noted
    raise typer.Exit(int(code or 0))


# Set once a command body runs under run_command: a 130 after that was reported by it; a 130
# before it is typer's own silent one (a Ctrl-C while typer still builds the command).
REPORTED: list[bool] = []


def echo_lines(lines: Iterable[str]) -> None:
    for line in lines:
        sys.stdout.write(line + "\n")
    sys.stdout.flush()
