"""`rtlctl signing setup|status|disable` over the relay's link alone (no MAVSDK needed).

Each works on raw frames: it listens for HEARTBEATs to find the vehicle and whether it signs,
and asks PARAM_REQUEST_READ (index 0, which every autopilot answers with a PARAM_VALUE) to
learn what the vehicle answers — signed, unsigned, or with the key given. SETUP_SIGNING has no
acknowledgement (ArduPilot sends none), so the proof of a setup is a signed read answered, and
the proof of a disable is an unsigned one answered.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from rtlctl.base import mavsign
from rtlctl.base.errors import NoVehicleError, SigningError, UsageError
from rtlctl.base.selection import id_list
from rtlctl.base.signingkey import SigningKey
from rtlctl.vehicle.signing.clock import SigningClock
from rtlctl.vehicle.signing.relay import SigningRelay, relayed

GCS_SYSID, GCS_COMPID = 245, 190  # MAVSDK's ground-station ids, so the vehicle sees one GCS
LISTEN_S = 1.2  # every vehicle on the link has sent a HEARTBEAT by then
PROBE_TRIES = 4
PROBE_WAIT_S = 0.6
MSG_HEARTBEAT, MSG_PARAM_VALUE = 0, 22
Confirm = Callable[[str], Awaitable[bool]]


@dataclass
class SigningStatus:
    sysid: int
    signs: bool  # its messages carry a signature
    accepts_unsigned: bool  # it answered an unsigned read
    key_verifies: bool | None  # the key given verifies its messages and it answers signed reads

    def as_dict(self) -> dict[str, Any]:
        return {"sysid": self.sysid, "signs": self.signs, "accepts_unsigned": self.accepts_unsigned,
                "key_verifies": self.key_verifies}


@dataclass
class _Link:
    """The relay's link side, with what was heard on it."""

    relay: SigningRelay
    signed: set[int] = field(default_factory=set)
    unsigned: set[int] = field(default_factory=set)
    answers: list[tuple[int, int, str]] = field(default_factory=list)  # (sysid, msgid, verdict)
    changed: asyncio.Event = field(default_factory=asyncio.Event)
    mav: Any = field(default_factory=lambda: mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID))

    def observe(self, frame: bytes, verdict: str) -> None:
        sysid, compid, msg_id = mavsign.source(frame)
        if msg_id == MSG_HEARTBEAT and compid == 1:
            (self.signed if mavsign.is_signed(frame) else self.unsigned).add(sysid)
        elif msg_id == MSG_PARAM_VALUE:
            self.answers.append((sysid, msg_id, verdict))
        self.changed.set()

    def send(self, msg: Any, *, sign: bool) -> None:
        self.relay.send(bytes(msg.pack(self.mav)), sign=sign)
        self.mav.seq = (self.mav.seq + 1) % 256


@contextlib.asynccontextmanager
async def _open(url: str, key: SigningKey | None) -> AsyncIterator[_Link]:
    if not relayed(url):
        raise UsageError(
            f"rtlctl signing works on udpin://, udpout:// and serial:// links; {url} is not one: "
            "connect over USB (serial:///dev/ttyACM0) or UDP"
        )
    relay = SigningRelay(key)
    link = _Link(relay)
    relay.observers.append(link.observe)
    try:
        await relay.open(url)
    except OSError as exc:
        relay.close()
        raise NoVehicleError(
            f"cannot open {url} ({exc.strerror}): close the program holding it, or pass another "
            "--connect URL"
        ) from None
    try:
        yield link
    finally:
        relay.close()


async def _find(link: _Link, url: str, sysid: int | None, timeout_s: float) -> int:
    """The vehicle to work on: the one heard, or --sysid; several need --sysid."""
    start = time.monotonic()
    while True:
        heard = link.signed | link.unsigned
        waited_s = time.monotonic() - start
        if sysid is not None and sysid in heard:
            return sysid
        if sysid is None and heard and waited_s >= LISTEN_S:
            if len(heard) > 1:
                raise UsageError(
                    f"several vehicles answer on {url} (system ids {id_list(tuple(sorted(heard)))})"
                    ": pick one with --sysid N"
                )
            return next(iter(heard))
        if waited_s >= max(timeout_s, LISTEN_S):
            raise NoVehicleError(
                f"no vehicle heard on {url} within {timeout_s:g} s: check the link and the "
                "--connect URL" + (f" (system id {sysid})" if sysid is not None else "")
            )
        link.changed.clear()
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(link.changed.wait(), 0.1)


async def _read_answers(link: _Link, sysid: int, *, sign: bool, passing: bool) -> bool:
    """Ask PARAM_REQUEST_READ (signed or not); True when a PARAM_VALUE from `sysid` comes back
    (with `passing`: one the relay's key verified)."""
    for _ in range(PROBE_TRIES):
        link.answers.clear()
        link.send(mavlink.MAVLink_param_request_read_message(sysid, 1, b"", 0), sign=sign)
        deadline = time.monotonic() + PROBE_WAIT_S
        while time.monotonic() < deadline:
            if any(s == sysid and (not passing or v in mavsign.PASSING)
                   for s, _m, v in link.answers):
                return True
            link.changed.clear()
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(link.changed.wait(), 0.05)
    return False


async def signing_status(url: str, key: SigningKey | None, sysid: int | None,
                         timeout_s: float) -> SigningStatus:
    async with _open(url, key) as link:
        target = await _find(link, url, sysid, timeout_s)
        accepts_unsigned = await _read_answers(link, target, sign=False, passing=False)
        key_ok = None
        if key is not None:
            key_ok = await _read_answers(link, target, sign=True, passing=True)
        return SigningStatus(target, target in link.signed, accepts_unsigned, key_ok)


def _setup_message(sysid: int, key: SigningKey, clock: SigningClock) -> Any:
    initial = 0 if key.is_zero else clock.next()
    return mavlink.MAVLink_setup_signing_message(sysid, 1, list(key.secret), initial)


async def setup_signing(url: str, new_key: SigningKey, current: SigningKey | None,
                        sysid: int | None, timeout_s: float, confirm: Confirm) -> int:
    """SETUP_SIGNING with `new_key` (signed with `current` when the vehicle already signs);
    then a read signed with the new key must answer. Returns the system id."""
    async with _open(url, current) as link:
        target = await _find(link, url, sysid, timeout_s)
        if target in link.signed and current is None:
            raise SigningError(
                f"this vehicle signs its messages: pass --signing-key with its current key to "
                f"change it (system id {target} on {url}); nothing was written to it"
            )
        question = (
            f"Send a new MAVLink signing key to vehicle {target} on {url}? The key crosses the "
            "link in clear: do this only over a link you trust (a USB cable), never over radio."
        )
        if not await confirm(question):
            raise SigningError("signing setup cancelled: nothing was sent to the vehicle")
        clock = link.relay.clock or SigningClock()
        for _ in range(2):  # no ack exists; a second copy covers a lost datagram
            link.send(_setup_message(target, new_key, clock), sign=current is not None)
        link.relay.use_key(new_key)
        if not await _read_answers(link, target, sign=True, passing=True):
            raise SigningError(
                f"vehicle {target} did not answer a read signed with the new key after "
                "SETUP_SIGNING: it may not support MAVLink signing, --signing-key may not be "
                "its current key, or the link lost the message; check with `rtlctl signing "
                "status` and run setup again"
            )
        return target


async def disable_signing(url: str, current: SigningKey, sysid: int | None, timeout_s: float,
                          confirm: Confirm) -> int:
    """SETUP_SIGNING with the all-zero key, signed with `current`; then an unsigned read must
    answer. Returns the system id."""
    async with _open(url, current) as link:
        target = await _find(link, url, sysid, timeout_s)
        question = (
            f"Turn MAVLink signing off on vehicle {target} on {url}? Anyone in radio range can "
            "then command it."
        )
        if not await confirm(question):
            raise SigningError("signing disable cancelled: nothing was sent to the vehicle")
        zero = SigningKey(bytes(32))
        clock = link.relay.clock or SigningClock()
        for _ in range(2):
            link.send(_setup_message(target, zero, clock), sign=True)
        if not await _read_answers(link, target, sign=False, passing=False):
            raise SigningError(
                f"vehicle {target} still ignores unsigned messages after the all-zero key: "
                "check --signing-key (the vehicle's current key) and try again"
            )
        return target
