"""The native signing path (rtlctl/vehicle/signing/_fastlink.c) against its reference,
rtlctl/base/mavsign.py (itself cross-checked against pymavlink in test_signing_wire.py): the
same datagrams through both must give the same bytes, verdicts, streams and system ids. The
end-to-end flights through it are in test_signing_sim.py (native and python)."""

from __future__ import annotations

import ctypes
import hashlib
import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base import mavsign
from rtlctl.vehicle.signing import native
from rtlctl.vehicle.signing._fastlink import Link
from tests.conftest import wait_until

pytestmark = pytest.mark.timeout(120)

KEY = hashlib.sha256(b"native cross-check").digest()
OTHER = hashlib.sha256(b"another key").digest()
NOW = mavsign.now_ticks()


def test_the_native_path_is_built() -> None:
    """`pip install` builds it (pyproject.toml's ext-modules); a machine where it silently did
    not would run the slower Python relay — here that is a failure, not a skip."""
    assert native.NATIVE_LINK is not None


def _link(clock: int = NOW, streams: dict[tuple[int, int, int], int] | None = None,
          ticks: int = NOW) -> Link:
    assert native.NATIVE_LINK is not None
    return native.NATIVE_LINK(-1, KEY, 5, ticks, clock, dict(streams or {}), [], True)


def _v2(sysid: int, compid: int, msg_id: int, payload: bytes, seq: int = 0) -> bytes:
    header = bytes([mavsign.STX_V2, len(payload), 0, 0, seq, sysid, compid,
                    msg_id & 0xFF, msg_id >> 8 & 0xFF, msg_id >> 16])
    return header + payload + bytes([0x5A, 0xA5])


def _v1(sysid: int, msg_id: int, payload: bytes) -> bytes:
    return bytes([mavsign.STX_V1, len(payload), 0, sysid, 1, msg_id]) + payload + b"\x11\x22"


frame_kinds = st.sampled_from(["good", "good", "good", "wrong_key", "unsigned", "radio", "v1"])


@st.composite
def datagrams(draw: st.DrawFn) -> bytes:
    """A datagram of a few frames: signed with the key (streams and timestamps from small
    sets, so replays and new-stream slack happen), with another key, unsigned, radio, v1,
    and sometimes a truncated tail."""
    out = []
    for _ in range(draw(st.integers(1, 5))):
        kind = draw(frame_kinds)
        payload = draw(st.binary(min_size=0, max_size=40))
        sysid, compid = draw(st.sampled_from([1, 2, 250])), draw(st.sampled_from([1, 190]))
        if kind == "v1":
            out.append(_v1(sysid, draw(st.sampled_from([0, 22, 109])), payload))
            continue
        msg_id = 109 if kind == "radio" else draw(st.sampled_from([0, 22, 23, 166, 12915]))
        frame = _v2(sysid, compid, msg_id, payload, draw(st.integers(0, 255)))
        if kind in ("good", "wrong_key"):
            stamp = NOW + draw(st.sampled_from([-100 * mavsign.TICKS_PER_S, -5, 0, 1, 2, 50]))
            frame = mavsign.sign_frame(frame, KEY if kind == "good" else OTHER,
                                       draw(st.sampled_from([0, 3])), stamp)
        out.append(frame)
    data = b"".join(out)
    if draw(st.booleans()) and len(data) > 3:
        data = data[: draw(st.integers(1, len(data) - 1))]
    return data


@settings(max_examples=300, deadline=None)
@given(st.lists(datagrams(), min_size=1, max_size=8), st.booleans())
def test_native_verify_is_verifier_filter(batch: list[bytes], known_stream: bool) -> None:
    streams = {(1, 1, 0): NOW} if known_stream else {}
    link = _link(streams=streams)
    ref = mavsign.Verifier(KEY, clock=NOW, streams=dict(streams))
    signed_ids: set[int] = set()
    unsigned_ids: set[int] = set()
    for data in batch:
        assert link.verify(data) == ref.filter(data, signed_ids, unsigned_ids)
    state = link.state()
    assert {k: v for k, v in state["counts"].items() if v} == +ref.counts
    assert state["streams"] == ref.streams
    assert state["clock"] == ref.clock
    assert state["signed_ids"] == signed_ids and state["unsigned_ids"] == unsigned_ids


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=255), st.integers(0, 2**24 - 1),
                          st.booleans()), min_size=1, max_size=4),
       st.integers(0, 10**6))
def test_native_sign_is_sign_frame_with_a_clock_that_never_goes_back(
        frames: list[tuple[bytes, int, bool]], clock_ahead: int) -> None:
    """Each v2 frame signed exactly as mavsign.sign_frame signs it, at a timestamp past both
    the signing clock and the newest verified one; an already signed frame re-signed; v1
    frames left out (they cannot carry a signature)."""
    link = _link(clock=NOW + clock_ahead, ticks=NOW)
    plain = [_v2(1, 190, msg_id, payload) for payload, msg_id, _ in frames]
    sent = [mavsign.sign_frame(f, OTHER, 9, 1) if resign else f
            for f, (_p, _m, resign) in zip(plain, frames, strict=True)]
    out = link.sign(b"".join(sent) + _v1(1, 0, b"abc"))
    stamps = []
    for (start, end), original in zip(mavsign.frames(out), plain, strict=True):
        frame = out[start:end]
        link_id, stamp = mavsign.frame_timestamp(frame)
        assert link_id == 5
        assert frame == mavsign.sign_frame(original, KEY, 5, stamp)
        stamps.append(stamp)
    assert len(stamps) == len(plain)
    assert stamps == sorted(set(stamps)) and stamps[0] > NOW + clock_ahead - 1
    assert link.state()["ticks"] == stamps[-1]


def test_a_frame_heard_before_the_handover_replayed_after_it_is_refused() -> None:
    """The verifier's streams go over to the native side: a capture from before still fails."""
    frame = mavsign.sign_frame(_v2(1, 1, 0, b"hb"), KEY, 0, NOW + 10)
    ref = mavsign.Verifier(KEY, clock=NOW)
    assert ref.verdict(frame) == "accepted"
    link = _link(streams=ref.streams)
    assert link.verify(frame) == b""
    assert link.state()["counts"]["replayed"] == 1


def test_start_and_stop_on_a_socket_without_mavsdk_traffic() -> None:
    """stop() ends the reading thread (woken by a datagram to its own address), so the socket
    may be closed and MAVSDK destroyed after it; a second stop() is harmless."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        assert native.NATIVE_LINK is not None
        link = native.NATIVE_LINK(sock.fileno(), KEY, 1, NOW, NOW, {}, [], True)
        calls: list[int] = []
        passed = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)(
            lambda _h, _p, n: calls.append(n))
        subscribe = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                     ctypes.c_void_p)(lambda _h, _cb, _u: 1)
        unsubscribe = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(
            lambda _h, _s: None)
        addr = [int(ctypes.cast(f, ctypes.c_void_p).value or 0)
                for f in (passed, subscribe, unsubscribe)]
        link.start(0, *addr)
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sender.sendto(mavsign.sign_frame(_v2(1, 1, 0, b"hb"), KEY, 0, NOW + 5),
                          sock.getsockname())
            sender.sendto(_v2(1, 1, 0, b"unsigned"), sock.getsockname())
            wait_until(lambda: link.state()["counts"]["unsigned"] == 1, 60,
                       what="the native thread to read both datagrams")
        finally:
            sender.close()
        link.stop(native.wake_address(sock))
        link.stop(native.wake_address(sock))
        state = link.state()
        assert state["counts"]["accepted"] == 1 and state["counts"]["unsigned"] == 1
        assert calls == [len(_v2(1, 1, 0, b"hb"))]
    finally:
        sock.close()


def test_inline_redirects_mavsdks_socket_calls_and_leaves_them_passing_through() -> None:
    """enter() finds MAVSDK's library loaded (as once the vehicles are chosen) and redirects
    its socket calls; a link cannot be carried twice; leave() hands the port back and a second
    leave() is harmless. The flights through it are in test_signing_sim.py (carrier inline)."""
    import mavsdk  # noqa: F401  # loads libcmavsdk, as a connection has by then

    link = _link()
    link.enter(47001)
    try:
        with pytest.raises(RuntimeError):
            link.enter(47002)
    finally:
        link.leave()
    link.leave()
    assert link.state()["refused_calls"] == 0
