"""The bare typer app: command modules register on it when they are imported (see __init__)."""

from __future__ import annotations

import typer

HELP = (
    "Upload and verify PX4 Return-mode (RTL) parameters, trigger Return and watch it live, "
    "and fly the return offboard when the autopilot cannot.\n\n"
    "Exit codes: 0 ok, 1 differences/check failed, 2 bad input, 3 no vehicle, "
    "4 refused, 5 pilot took over, 6 mode change/failsafe, 7 link lost, 8 timeout, "
    "9 unsupported by this autopilot, 10 returned but the --record file is incomplete, "
    "11 MAVLink signing (the vehicle signs: --signing-key; or another key), "
    "74 stdout could not be written, 130 interrupted (143 SIGTERM, 129 SIGHUP)."
)


def new_app() -> typer.Typer:
    """The rtlctl app as a command line meets it (also built around one command, see
    cli/__init__.py), so every build has the same help and settings."""
    return typer.Typer(
        name="rtlctl",
        help=HELP,
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        rich_markup_mode=None,
    )


app = new_app()



def _version(value: bool) -> None:
    if value:
        from rtlctl import __version__

        typer.echo(f"rtlctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Keeps `rtlctl` a command group whatever commands are registered."""
