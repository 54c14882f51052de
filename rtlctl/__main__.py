"""`rtlctl` and `python -m rtlctl`.

The CLI is imported inside `run()` so that a Ctrl-C while it is still loading (a slow machine
takes a second or more) is the same one line and exit 130 as a Ctrl-C later, never a traceback;
SIGTERM and SIGHUP take the same path (exit 143, 129: rtlctl/base/stopsignals.py).
The process's streams are made safe first (rtlctl/cli/streams.py): a closed, full, broken or
non-UTF-8 stdout costs the output, never the command, and ends in one documented exit code.
"""

from __future__ import annotations

import sys

_STARTING = "rtlctl: interrupted (Ctrl-C) while starting; nothing was sent to the vehicle.\n"


def run() -> None:
    code: object = 0
    try:
        from rtlctl.base import stopsignals

        stopsignals.install()  # SIGTERM, SIGHUP: the same path as Ctrl-C, from here on
        _bind_link_early(sys.argv)
        from rtlctl.cli import streams

        streams.install()
        from rtlctl.cli import main
    except KeyboardInterrupt:
        _quietly(_said(_STARTING))
        _stop_now(_stop_code())
    try:
        main()
    except SystemExit as exc:
        code = exc.code
    except KeyboardInterrupt:  # after the command's own handling: it had finished its work
        code = _finishing()
    finally:
        prebind = sys.modules.get("rtlctl.vehicle.prebind")
        if prebind is not None:
            prebind.release()  # a port bound for a command that never opened it
    while True:
        try:
            _hold_stop_signals()
            break
        except KeyboardInterrupt:  # between the command's end and the hold
            code = _finishing()
    sys.exit(streams.exit_code(code if isinstance(code, int) else (0 if code is None else 1)))


NO_LINK_COMMANDS = frozenset({"sim", "demo", "plot"})  # no --connect


def _bind_link_early(argv: list[str]) -> None:
    """Bind the udpin:// port the command line names before typer and MAVSDK load, so that the
    listen before the first write runs meanwhile (rtlctl/vehicle/prebind.py says why). Read
    from argv without typer: a guess its parse contradicts costs nothing (the relay adopts the
    socket only for exactly the URL it opens). Never for --help or a command without a link;
    never a udpout:// or serial link (nothing to keep before rtlctl speaks; opening a serial
    port can reset a board)."""
    import os

    if len(argv) < 2 or argv[1] in NO_LINK_COMMANDS or argv[1].startswith("-") or "--help" in argv:
        return
    url: str | None = None
    args = iter(argv[2:])
    for arg in args:
        if arg == "--":
            break
        if arg in ("--connect", "-c"):
            url = next(args, None)
        elif arg.startswith("--connect="):
            url = arg.split("=", 1)[1]
    if url is None:
        from rtlctl.vehicle.urls import DEFAULT_CONNECT

        url = os.environ.get("RTLCTL_CONNECT") or DEFAULT_CONNECT
    host, _sep, port = url.removeprefix("udpin://").rpartition(":")
    if url.startswith("udpin://") and host and port.isascii() and port.isdigit():
        from rtlctl.vehicle import prebind

        prebind.bind(host, int(port))


def _stop_now(code: int) -> None:
    """Stopped while starting: nothing is open but the port bound early, nothing is written,
    so the process ends here, without Python's shutdown — in which a Ctrl-C landing while
    the interpreter was still loading ended the process as killed by SIGINT (-2) after the
    line had been printed, about 1 start in 25 (CI)."""
    import os

    os._exit(code)


def _finishing() -> int:
    _quietly(_said("rtlctl: interrupted (Ctrl-C) while finishing; the command was complete.\n"))
    return _stop_code()


def _hold_stop_signals() -> None:
    """The command is over: a stop signal from here on is ignored. Python resets SIGINT to the
    default action late in its shutdown, and a Ctrl-C landing there killed the process (exit
    -2, no word) after its work was done. Blocking it on this thread was not enough: the
    kernel hands a process's signal to any thread that does not block it (MAVSDK's, the
    executor's). Ignored is process-wide, and Python's shutdown leaves an ignored signal so."""
    import signal

    stopsignals = sys.modules.get("rtlctl.base.stopsignals")
    held = stopsignals.STOP_SIGNALS if stopsignals is not None else (signal.SIGINT,)
    for sig in held:
        signal.signal(sig, signal.SIG_IGN)


def _stop_code() -> int:
    """130 for Ctrl-C, 143 SIGTERM, 129 SIGHUP (a signal before stopsignals loaded: 130)."""
    stopsignals = sys.modules.get("rtlctl.base.stopsignals")
    return 130 if stopsignals is None else int(stopsignals.code())


def _said(line: str) -> str:
    stopsignals = sys.modules.get("rtlctl.base.stopsignals")
    return line if stopsignals is None else str(stopsignals.said(line))


def _quietly(line: str) -> None:
    try:
        sys.stderr.write(line)
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        pass


if __name__ == "__main__":
    run()
