"""Where the signing relay meets `connect_fleet`: opening it for a URL, and the errors that name
signing (exit 11) instead of "no vehicle" when the key — or its absence — is the reason."""

from __future__ import annotations

from rtlctl.base.errors import SigningError, UsageError
from rtlctl.base.selection import id_list
from rtlctl.base.signingkey import SigningKey
from rtlctl.vehicle.signing.relay import SigningRelay, relayed
from rtlctl.vehicle.urls import cannot_open


async def open_relay(url: str, key: SigningKey | None) -> tuple[SigningRelay, str] | None:
    """The signing relay for a UDP or serial link (with or without a key), else None: MAVSDK
    opens TCP itself, and a TCP link cannot sign yet."""
    if not relayed(url):
        if key is not None:
            raise UsageError(
                f"MAVLink signing works on udpin://, udpout:// and serial:// links; {url} is "
                "not one: connect over UDP or serial, or leave out the signing key"
            )
        return None
    relay = SigningRelay(key)
    try:
        return relay, await relay.open(url)
    except OSError as exc:
        relay.close()
        reason = "BIND_ERROR" if url.startswith("udpin") else (exc.strerror or "OS_ERROR")
        raise cannot_open(url, reason) from None


def key_refuses_all(relay: SigningRelay) -> bool:
    """With a key, frames came and the key refused every one: waiting longer changes nothing."""
    stats = relay.stats
    return stats.signing and not stats.counts["accepted"] and stats.dropped() > 0


def _key_hint() -> str:
    return "(or RTLCTL_SIGNING_KEY / --signing-key-file, which `ps` does not show)"


def refuse_unkeyed(url: str, relay: SigningRelay, chosen: list[int] | tuple[int, ...]) -> None:
    """Without a key, a chosen vehicle that signs is named before anything is written."""
    if relay.stats.signing:
        return
    signing = sorted(set(chosen) & relay.stats.signed_sysids)
    if signing:
        raise SigningError(
            f"this vehicle signs its messages: pass --signing-key with its key {_key_hint()} "
            f"(system id {id_list(tuple(signing))} on {url}); nothing was written to it"
        )


def signing_refused(url: str, relay: SigningRelay) -> SigningError | None:
    """Why nothing passed the relay, when it was the key: None when nothing was heard at all."""
    stats = relay.stats
    if not stats.signing:
        return None
    if stats.counts["bad_signature"] or stats.counts["replayed"]:
        return SigningError(
            f"the messages on {url} are signed with another key than the signing key given "
            "(MAVLink signing): check --signing-key, RTLCTL_SIGNING_KEY or --signing-key-file; "
            "nothing was written to the vehicle"
        )
    if stats.counts["unsigned"]:
        return SigningError(
            f"the vehicle on {url} does not sign its messages, and with a signing key rtlctl "
            "accepts only signed ones: leave out the signing key, or set the vehicle up over a "
            "trusted link with `rtlctl signing setup`"
        )
    return None
