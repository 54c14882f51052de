"""`rtlctl signing setup|status|disable`: parse, call rtlctl.vehicle.signing.commands, render."""

from __future__ import annotations

import json
import sys
from typing import TYPE_CHECKING, Annotated

import typer

from rtlctl.base.errors import UsageError
from rtlctl.cli.options import (
    DEFAULT_CONNECT,
    ConnectOpt,
    JsonOpt,
    SigningKeyFileOpt,
    SigningKeyOpt,
    SysidOpt,
    TimeoutOpt,
    YesOpt,
)
from rtlctl.cli.root import app
from rtlctl.cli.runner import echo_lines, run_command

if TYPE_CHECKING:
    from rtlctl.base.signingkey import SigningKey

EXIT_CODES = (
    "Exit codes: 0 done; 2 bad option, key or key file (nothing sent); 3 no vehicle heard; "
    "11 signing: the vehicle signs and no or another key was given, it did not answer the "
    "proof, or the confirmation was declined."
)

signing_app = typer.Typer(
    name="signing",
    help=(
        "MAVLink 2 message signing: set the vehicle's key (over a trusted link such as USB), "
        "see whether it signs, turn it off. Every other command then takes the key with "
        "--signing-key, RTLCTL_SIGNING_KEY or --signing-key-file.\n\n" + EXIT_CODES
    ),
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(signing_app, name="signing")


def _one_sysid(sysid: list[int] | None) -> int | None:
    if sysid and len(sysid) > 1:
        raise UsageError("rtlctl signing works on one vehicle at a time: give one --sysid")
    return sysid[0] if sysid else None


def _confirmer(yes: bool):  # type: ignore[no-untyped-def]
    async def confirm(question: str) -> bool:
        if yes:
            return True
        if not sys.stdin.isatty():
            raise UsageError(f"{question} Pass --yes to confirm without a terminal.")
        import asyncio

        return bool(await asyncio.to_thread(typer.confirm, question, default=False, err=True))

    return confirm


def _new_key(key: str | None, key_file: str | None) -> SigningKey:
    from rtlctl.base.signingkey import key_from_file, key_from_text

    if (key is None) == (key_file is None):
        raise UsageError("give the new signing key with --key KEY or --key-file PATH (one)")
    new = key_from_file(key_file) if key_file is not None else key_from_text(key or "")
    if new.is_zero:
        raise UsageError("the all-zero key turns signing off: use `rtlctl signing disable`")
    return new


@signing_app.command("setup")
def signing_setup(
    key: Annotated[
        str | None,
        typer.Option("--key", metavar="KEY", envvar="RTLCTL_NEW_SIGNING_KEY", show_default=False,
                     help="The new key: 64 hex digits or a passphrase (SHA-256, as MAVProxy). "
                     "Visible in `ps` on the command line: prefer RTLCTL_NEW_SIGNING_KEY or "
                     "--key-file."),
    ] = None,
    key_file: Annotated[
        str | None,
        typer.Option("--key-file", metavar="PATH",
                     help="Read the new key from PATH (first line; chmod 600)."),
    ] = None,
    yes: YesOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    sysid: SysidOpt = None,
) -> None:
    """Give the vehicle a MAVLink signing key (SETUP_SIGNING), then prove it: a read signed
    with the new key must answer. Do it over a link you trust (a USB cable): the key crosses
    the link in clear. Asks for confirmation unless --yes. A vehicle that already signs needs
    its current key (--signing-key) to take a new one. From then on the vehicle ignores
    unsigned messages: pass the key to every rtlctl command.

    Example (USB cable): rtlctl signing setup --key-file crew.key -c serial:///dev/ttyACM0

    Exit codes: 0 set up and proven; 2 bad option, key or key file, or no terminal and no
    --yes (nothing sent); 3 no vehicle heard; 11 the vehicle signs and --signing-key (its
    current key) is missing, the setup was declined, or no signed read answered.
    """
    from rtlctl.base.signingkey import active
    from rtlctl.vehicle.signing.commands import setup_signing

    async def body() -> int:
        new = _new_key(key, key_file)
        target = await setup_signing(connect, new, active(), _one_sysid(sysid), timeout,
                                     _confirmer(yes))
        echo_lines([f"signing set up on vehicle {target}: it answered a read signed with the "
                    "new key; pass the key to every command (RTLCTL_SIGNING_KEY or "
                    "--signing-key-file)"])
        return 0

    run_command(body)


@signing_app.command("status")
def signing_status(
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    sysid: SysidOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Whether the vehicle signs its messages, whether it accepts unsigned ones (an unsigned
    read is tried), and, with a key, whether the key verifies. Reads only.

    Exit codes: 0 shown; 2 bad option, key or key file; 3 no vehicle heard.
    """
    from rtlctl.base.signingkey import active
    from rtlctl.vehicle.signing.commands import signing_status as status_of

    async def body() -> int:
        found = await status_of(connect, active(), _one_sysid(sysid), timeout)
        if json_out:
            typer.echo(json.dumps(found.as_dict(), indent=2))
            return 0
        verifies = {None: "no key given", True: "yes", False: "no"}[found.key_verifies]
        echo_lines([
            f"vehicle {found.sysid} on {connect}",
            f"  signs its messages:       {'yes' if found.signs else 'no'}",
            f"  accepts unsigned ones:    {'yes' if found.accepts_unsigned else 'no'}",
            f"  the signing key verifies: {verifies}",
        ])
        return 0

    run_command(body)


@signing_app.command("disable")
def signing_disable(
    yes: YesOpt = False,
    connect: ConnectOpt = DEFAULT_CONNECT,
    signing_key: SigningKeyOpt = None,
    signing_key_file: SigningKeyFileOpt = None,
    timeout: TimeoutOpt = 10.0,
    sysid: SysidOpt = None,
) -> None:
    """Turn signing off: SETUP_SIGNING with the all-zero key, signed with the vehicle's current
    key (--signing-key); then an unsigned read must answer. Asks for confirmation unless --yes.

    Exit codes: 0 signing off and proven; 2 bad option or no key given (nothing sent); 3 no
    vehicle heard; 11 declined, or the vehicle still ignores unsigned messages (wrong key?).
    """
    from rtlctl.base.signingkey import active
    from rtlctl.vehicle.signing.commands import disable_signing

    async def body() -> int:
        current = active()
        if current is None:
            raise UsageError("give the vehicle's current key (--signing-key, RTLCTL_SIGNING_KEY "
                             "or --signing-key-file): a signing vehicle ignores anything else")
        target = await disable_signing(connect, current, _one_sysid(sysid), timeout,
                                       _confirmer(yes))
        echo_lines([f"signing disabled on vehicle {target}: it answered an unsigned read"])
        return 0

    run_command(body)
