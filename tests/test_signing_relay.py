"""The signing relay on its own (real sockets on 127.0.0.1 for the link, MAVSDK's raw side
stood in for): what it forwards, signs and refuses, on the loop and on its thread; and the
option errors that stop a command before it connects."""

from __future__ import annotations

import asyncio
import hashlib
import os
import queue
import socket
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from rtlctl.base import mavsign
from rtlctl.base.errors import ExitCode
from rtlctl.base.signingkey import SigningKey
from rtlctl.vehicle.signing.clock import SigningClock
from rtlctl.vehicle.signing.relay import SigningRelay
from tests.cli_inproc import run_inproc
from tests.ports import free_udp_port

pytestmark = pytest.mark.timeout(60)

KEY = hashlib.sha256(b"relay key").digest()


def _frame(sysid: int, key: bytes | None = None, stamp: int = 0) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = stamp
    return bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav))


async def _recv(sock: socket.socket, timeout_s: float = 5.0) -> bytes:
    loop = asyncio.get_running_loop()
    return await asyncio.wait_for(loop.sock_recv(sock, 65535), timeout_s)


def _udp() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


class _RawSide:
    """MAVSDK's side of the relay's `raw://` connection, as the relay sees it (RawLink): the
    bytes it is handed, and MAVSDK's sends. The relay's thread hands bytes over too, hence a
    thread-safe queue. End to end with MAVSDK itself: tests/test_signing_sim.py."""

    def __init__(self) -> None:
        self.received: queue.Queue[bytes] = queue.Queue()
        self.callback: Callable[[bytes], None] | None = None

    def pass_received_raw_bytes(self, data: bytes) -> None:
        self.received.put(data)

    def subscribe_raw_bytes_to_be_sent(self, callback: Callable[[bytes], None]) -> object:
        self.callback = callback
        return 7

    def unsubscribe_raw_bytes_to_be_sent(self, handle: object) -> None:
        assert handle == 7
        self.callback = None

    def sends(self, data: bytes) -> None:
        assert self.callback is not None, "the relay is not subscribed to MAVSDK's sends"
        self.callback(data)

    async def got(self, timeout_s: float = 5.0) -> bytes:
        return await asyncio.to_thread(self.received.get, timeout=timeout_s)


@dataclass
class _Unkeyed:
    """A relay without a key on a udpin link, a vehicle on a socket of its own, MAVSDK's side."""

    relay: SigningRelay
    vehicle: socket.socket
    mavsdk: _RawSide
    link: tuple[str, int]

    def from_vehicle(self, data: bytes) -> None:
        self.vehicle.sendto(data, self.link)

    def from_mavsdk(self, data: bytes) -> None:
        self.mavsdk.sends(data)


@asynccontextmanager
async def _unkeyed_relay() -> AsyncIterator[_Unkeyed]:
    port = free_udp_port()
    relay = SigningRelay(None)
    await relay.open(f"udpin://127.0.0.1:{port}")
    vehicle, mavsdk = _udp(), _RawSide()
    relay.attach(mavsdk)
    try:
        yield _Unkeyed(relay, vehicle, mavsdk, ("127.0.0.1", port))
    finally:
        relay.close()
        vehicle.close()


@pytest.mark.parametrize("on_thread", [False, True], ids=["loop", "thread"])
async def test_relay_signs_outgoing_and_verifies_incoming(tmp_path: Path, on_thread: bool) -> None:
    port = free_udp_port()
    relay = SigningRelay(SigningKey(KEY), SigningClock(tmp_path / "signing.json"))
    assert await relay.open(f"udpin://127.0.0.1:{port}") == "raw://"  # no loopback port
    mavsdk, vehicle = _RawSide(), _udp()
    try:
        relay.attach(mavsdk)
        if on_thread:
            relay.run_on_thread()
        now = mavsign.now_ticks()
        vehicle.sendto(_frame(1, KEY, now), ("127.0.0.1", port))
        vehicle.sendto(_frame(1, None), ("127.0.0.1", port))  # unsigned: dropped
        vehicle.sendto(_frame(1, KEY, now), ("127.0.0.1", port))  # replayed: dropped
        vehicle.sendto(_frame(1, KEY, now + 1), ("127.0.0.1", port))
        assert await mavsdk.got() == mavsign.strip_signature(_frame(1, KEY, now))
        assert await mavsdk.got() == mavsign.strip_signature(_frame(1, KEY, now + 1))
        mavsdk.sends(_frame(245))
        out = await _recv(vehicle)
        assert mavsign.is_signed(out) and mavsign.strip_signature(out) == _frame(245)
        assert mavsign.Verifier(KEY).verdict(out) == "accepted"
        assert relay.stats.counts["accepted"] == 2
        assert relay.stats.counts["unsigned"] == 1 and relay.stats.counts["replayed"] == 1
        assert relay.stats.dropped() == 2
    finally:
        relay.close()
        vehicle.close()
    assert mavsdk.callback is None and not relay.is_open  # unsubscribed, thread stopped


async def test_frames_before_mavsdk_attaches_are_kept_only_from_the_last_moment() -> None:
    """What the kernel kept while MAVSDK loaded goes to it on attach, but only the last
    EARLY_KEEP_S of it: an older backlog at once would look like two senders of one id."""
    from rtlctl.vehicle.signing import relay as relay_module

    port = free_udp_port()
    relay = SigningRelay(None)
    await relay.open(f"udpin://127.0.0.1:{port}")
    mavsdk, vehicle = _RawSide(), _udp()
    try:
        vehicle.sendto(_frame(1), ("127.0.0.1", port))
        vehicle.sendto(_frame(2), ("127.0.0.1", port))
        for _ in range(500):
            if len(relay._early) == 2:
                break
            await asyncio.sleep(0.01)  # the loop reads the link; the event is the list filling
        assert len(relay._early) == 2
        when, first = relay._early[0]
        relay._early[0] = (when - 2 * relay_module.EARLY_KEEP_S, first)  # as if long ago
        relay.attach(mavsdk)
        assert await mavsdk.got() == _frame(2)
        assert mavsdk.received.empty()
    finally:
        relay.close()
        vehicle.close()


async def test_after_detach_nothing_reaches_mavsdk_and_the_thread_has_stopped() -> None:
    """MAVSDK is destroyed right after the relay detaches (vehicle/fleet.py): the reading
    thread has stopped, and nothing is handed over or kept for it."""
    async with _unkeyed_relay() as u:
        u.relay.run_on_thread()
        thread = u.relay._thread
        assert thread is not None and thread.is_alive()
        u.from_vehicle(_frame(1))
        assert await u.mavsdk.got() == _frame(1)  # read on the thread
        u.relay.detach()
        assert not thread.is_alive() and u.mavsdk.callback is None
        u.from_vehicle(_frame(2))
        u.relay.drain_now()
        assert u.mavsdk.received.empty() and not u.relay._early


async def test_without_a_key_the_relay_passes_bytes_and_notes_who_signs() -> None:
    async with _unkeyed_relay() as u:
        u.from_mavsdk(_frame(245))
        signed = _frame(3, KEY, 5)
        u.from_vehicle(signed)
        assert await u.mavsdk.got() == signed
        assert u.relay.stats.signed_sysids == {3} and not u.relay.stats.signing
        u.from_mavsdk(_frame(245))  # the vehicle is heard now: MAVSDK reaches it
        assert await _recv(u.vehicle) == _frame(245)


def test_a_key_on_a_tcp_or_serial_link_is_refused_before_connecting() -> None:
    run = run_inproc(["status", "--connect", "tcpout://127.0.0.1:5760", "--timeout", "1"],
                     env={"RTLCTL_SIGNING_KEY": "secret words"})
    assert run.code == ExitCode.USAGE and run.is_one_line_error(), run.stderr
    assert "udpin://" in run.stderr and "secret words" not in run.stderr


def test_signing_exit_code_is_eleven_as_the_readme_says() -> None:
    assert int(ExitCode.SIGNING) == 11


def test_stream_framer_cuts_frames_across_reads_and_skips_noise() -> None:
    from rtlctl.vehicle.signing.serialport import StreamFramer

    a, b = _frame(1), _frame(2, KEY, 9)
    stream = b"\x00\x11" + a + b"\x42" + b
    framer = StreamFramer()
    got = []
    for i in range(0, len(stream), 7):
        got += framer.feed(stream[i : i + 7])
    assert got == [a, b]


def test_a_state_folder_that_cannot_be_made_is_a_usage_error(tmp_path: Path) -> None:
    from rtlctl.base.errors import UsageError

    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    with pytest.raises(UsageError, match="XDG_STATE_HOME"):
        SigningClock(blocker / "rtlctl" / "signing.json")


async def test_without_a_key_the_relay_may_step_aside_until_a_signed_frame_is_seen() -> None:
    """The step-aside (vehicle/fleet.py hands a udpin link to MAVSDK) is for links where
    nothing signs: a signed frame anywhere in a datagram, even behind an unsigned one from
    another vehicle, keeps the relay — and the signing vehicle is still named."""
    async with _unkeyed_relay() as u:
        u.from_mavsdk(_frame(245))
        u.from_vehicle(_frame(1))
        assert await u.mavsdk.got() == _frame(1)  # passed untouched
        assert u.relay.can_step_aside() and u.relay.stats.unsigned_sysids == {1}
        packed = _frame(2) + _frame(4, KEY, 5)  # a router's datagram: unsigned, then signed
        u.from_vehicle(packed)
        assert await u.mavsdk.got() == packed
        assert u.relay.stats.signed_sysids == {4} and not u.relay.can_step_aside()
    assert not u.relay.is_open


async def test_without_a_key_a_copy_heard_keeps_the_relay() -> None:
    """One vehicle over two routes: the relay leaves each copy out, which MAVSDK alone would
    not, so it stays."""
    async with _unkeyed_relay() as u:
        u.from_mavsdk(_frame(245))
        u.from_vehicle(_frame(1))
        assert await u.mavsdk.got() == _frame(1)
        u.from_vehicle(_frame(1))  # the same frame again: a copy
        u.from_vehicle(_frame(2))
        assert await u.mavsdk.got() == _frame(2)
        assert u.relay.sequences.copies == 1 and not u.relay.can_step_aside()


async def test_the_relay_never_steps_aside_with_a_key_or_on_udpout(tmp_path: Path) -> None:
    keyed = SigningRelay(SigningKey(KEY), SigningClock(tmp_path / "signing.json"))
    udpout = SigningRelay(None)
    watched = SigningRelay(None)
    try:
        await keyed.open(f"udpin://127.0.0.1:{free_udp_port()}")
        await udpout.open(f"udpout://127.0.0.1:{free_udp_port()}")
        await watched.open(f"udpin://127.0.0.1:{free_udp_port()}")
        watched.observers.append(lambda _frame, _verdict: None)  # `rtlctl signing` reads frames
        assert not keyed.can_step_aside() and not udpout.can_step_aside()
        assert not watched.can_step_aside()
    finally:
        for relay in (keyed, udpout, watched):
            relay.close()
