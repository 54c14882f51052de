"""Options shared by every command that talks to a vehicle, so they read the same everywhere."""

from __future__ import annotations

from typing import Annotated

import typer

from rtlctl.base.inputs import MAX_DURATION_S, number_option
from rtlctl.vehicle.urls import DEFAULT_CONNECT as DEFAULT_CONNECT

ConnectOpt = Annotated[
    str,
    typer.Option(
        "--connect",
        "-c",
        envvar="RTLCTL_CONNECT",
        help=(
            "MAVLink connection URL: udpin://HOST:PORT (listen), udpout://HOST:PORT, "
            "tcpout://HOST:PORT, serial:///dev/ttyUSB0:57600. Default listens on loopback only, "
            "where PX4 SITL and `rtlctl sim` send; use udpin://0.0.0.0:14540 to accept "
            "vehicles on every interface (anyone on the network can then inject MAVLink)."
        ),
    ),
]
TimeoutOpt = Annotated[
    float,
    typer.Option(
        "--timeout",
        "-t",
        callback=number_option("--timeout", 0.1, MAX_DURATION_S, "s"),
        help=f"Seconds to wait for the vehicle to be heard, 0.1-{MAX_DURATION_S:g}.",
    ),
]
JsonOpt = Annotated[
    bool, typer.Option("--json", help="Machine-readable JSON on stdout instead of tables.")
]
YesOpt = Annotated[
    bool, typer.Option("--yes", "-y", help="Do not ask for confirmation (needed without a TTY).")
]
SysidOpt = Annotated[
    list[int] | None,
    typer.Option(
        "--sysid",
        metavar="N",
        help=(
            "Work on the vehicle with MAVLink system id N when several answer on the link; "
            "repeat for several (commands that take --all). Without --sysid/--all, one vehicle "
            "is used as is and several are an error listing the ids that answered (exit 2)."
        ),
    ),
]
AllOpt = Annotated[
    bool,
    typer.Option(
        "--all",
        help="Work on every vehicle that answers on the link (rtlctl listens 1 s for them).",
    ),
]


def _take_key(value: str | None) -> str | None:
    from rtlctl.base.signingkey import choose_text

    choose_text(value)
    return None  # the key goes no further than base/signingkey: never into a command's locals


def _take_key_file(value: str | None) -> str | None:
    from rtlctl.base.signingkey import choose_file

    choose_file(value)
    return value


SigningKeyOpt = Annotated[
    str | None,
    typer.Option(
        "--signing-key",
        metavar="KEY",
        envvar="RTLCTL_SIGNING_KEY",
        show_envvar=True,
        show_default=False,
        callback=_take_key,
        help=(
            "MAVLink 2 signing key: 64 hex digits, or a passphrase (hashed with SHA-256 as "
            "MAVProxy and Mission Planner do). rtlctl then signs what it sends and accepts only "
            "messages signed with it. On the command line the key is visible to every user "
            "(ps): prefer RTLCTL_SIGNING_KEY or --signing-key-file."
        ),
    ),
]
SigningKeyFileOpt = Annotated[
    str | None,
    typer.Option(
        "--signing-key-file",
        metavar="PATH",
        callback=_take_key_file,
        help="Read the signing key from PATH (first line); the file must be readable by its "
        "owner only (chmod 600).",
    ),
]
