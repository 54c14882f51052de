"""The rtlctl CLI: each command lives in its own module and only parses, calls and renders;
a command line loads only the module of the command it runs (COMMAND_MODULES)."""

from __future__ import annotations

import functools
from typing import Any

import typer

from rtlctl.base import stopsignals
from rtlctl.cli.root import app as _app
from rtlctl.cli.root import new_app
from rtlctl.cli.runner import REPORTED

# Which module registers each command: `rtlctl set-params` imports rtlctl.cli.params and no
# other command's module (their imports are a third of the start-up before connecting).
# tests/test_startup.py checks this map against what the modules register.
COMMAND_MODULES: dict[str, str] = {
    "check": "check",
    "demo": "demo",
    "set-params": "params",
    "get-params": "params",
    "diff": "params",
    "plan": "plan",
    "plot": "plot",
    "rally": "rally",
    "return": "ret",
    "watch": "ret",
    "sim": "sim",
    "signing": "signing",
    "status": "status",
}


def load_commands(name: str | None = None) -> typer.Typer:
    """Register the command `name` (every command when it is None or unknown) on the app."""
    import importlib

    module = COMMAND_MODULES.get(name or "")
    for mod in [module] if module else sorted(set(COMMAND_MODULES.values())):
        importlib.import_module(f"rtlctl.cli.{mod}")
    return _app


def __getattr__(name: str) -> Any:
    """`from rtlctl.cli import app` gives the app with every command registered."""
    if name == "app":
        return load_commands()
    raise AttributeError(name)


# Click's usage-error class, wherever this typer takes click from (vendored in newer releases).
_UsageError: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError"
)


def _command_name(args: list[str]) -> str | None:
    """The subcommand a command line runs (its first word that is not an option), if any."""
    for arg in args:
        if not arg.startswith("-"):
            return arg
        if arg == "--":
            return None
    return None


def _registered_name(info: Any) -> str:
    return str(info.name or info.callback.__name__.lower().replace("_", "-"))


@functools.cache
def _click_command(name: str | None = None) -> Any:
    """What `app()` builds on every call, built once per process — and for a known subcommand
    only that one: building every parameter of every command is CPU that `rtlctl return`
    would otherwise pay before it connects.
    """
    app = load_commands(name)
    commands = [c for c in app.registered_commands if _registered_name(c) == name]
    groups = [g for g in app.registered_groups if name is not None and g.name == name]
    if not (commands or groups):
        return typer.main.get_command(load_commands())  # --help, --version, an unknown name
    only = new_app()
    only.registered_callback = app.registered_callback
    only.registered_commands = commands
    only.registered_groups = groups
    return typer.main.get_command(only)


_INTERRUPTED = "rtlctl: interrupted (Ctrl-C); nothing was sent to the vehicle."


def _from_interrupt(exc: BaseException) -> bool:
    """A Ctrl-C that a library turned into another error on its way out: mavsdk's __init__
    imports inside `try: ... except PackageNotFoundError:`, and a KeyboardInterrupt landing in
    that import makes the except clause itself fail (NameError), the interrupt as its context.
    It is still the crew's Ctrl-C (one line, exit 130), never a traceback."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__context__
    return False


def main(argv: list[str] | None = None) -> None:
    """Entry point: click's usage errors become one line too, like every other rtlctl error.

    `argv` (default: sys.argv) lets tests run the very path a shell runs, in-process.
    """
    import sys

    try:
        if argv is None:
            command = _click_command(_command_name(sys.argv[1:]))
            code = command.main(standalone_mode=False)
        else:
            command = _click_command(_command_name(argv))
            code = command.main(args=argv, prog_name="rtlctl", standalone_mode=False)
    except _UsageError as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            typer.echo(ctx.get_help())
            sys.exit(2)
        where = ctx.command_path if ctx is not None else "rtlctl"
        message = exc.format_message()  # type: ignore[attr-defined]
        typer.echo(f"rtlctl: {message} (see '{where} --help')", err=True)
        sys.exit(2)
    except typer.Exit as exc:
        code = exc.exit_code
    except (typer.Abort, KeyboardInterrupt):
        typer.echo(stopsignals.said(_INTERRUPTED), err=True)
        sys.exit(int(stopsignals.code()))
    except Exception as exc:
        if not _from_interrupt(exc):
            raise
        typer.echo(stopsignals.said(_INTERRUPTED), err=True)  # see _from_interrupt
        sys.exit(int(stopsignals.code()))
    if code == 130 and not REPORTED:  # typer turns a Ctrl-C (SIGTERM, SIGHUP) into a silent 130
        typer.echo(stopsignals.said(_INTERRUPTED), err=True)
        code = int(stopsignals.code())
    sys.exit(code if isinstance(code, int) else 0)
