"""MAVLink 2 signing on raw frames (rtlctl.base.mavsign), keys and the signing clock, checked
against pymavlink's own signing byte for byte."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from rtlctl.base import mavsign, signingkey
from rtlctl.base.errors import UsageError
from rtlctl.base.signingkey import SigningKey, key_from_file, key_from_text
from rtlctl.vehicle.signing import clock as clock_mod
from rtlctl.vehicle.signing.clock import RESERVE_TICKS, SigningClock

pytestmark = pytest.mark.timeout(60)

KEY = hashlib.sha256(b"field crew key").digest()


def _mav(key: bytes | None = None, link_id: int = 0, stamp: int = 0, sysid: int = 245) -> Any:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = stamp
    return mav


def _messages() -> st.SearchStrategy[Any]:
    name = st.text(alphabet="ABCDEFGHIJKLMNOPQRSTUVWXYZ_", min_size=1, max_size=16)
    return st.one_of(
        st.builds(lambda n, v: mavlink.MAVLink_param_set_message(1, 1, n.encode(), v, 9),
                  name, st.floats(-1e6, 1e6, allow_nan=False, width=32)),
        st.builds(lambda c, p: mavlink.MAVLink_command_long_message(1, 1, c, 0, p, 0, 0, 0, 0,
                                                                    0, 0),
                  st.integers(0, 65535), st.floats(-100, 100, width=32)),
        st.just(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)),
        st.builds(lambda s: mavlink.MAVLink_statustext_message(4, s.encode(), 0, 0),
                  st.text(alphabet="abc xyz", max_size=50)),
    )


@settings(max_examples=150, deadline=None)
@given(msg=_messages(), link_id=st.integers(0, 255), stamp=st.integers(0, 2**48 - 1),
       seq=st.integers(0, 255))
def test_sign_frame_equals_pymavlink_byte_for_byte(msg: Any, link_id: int, stamp: int,
                                                   seq: int) -> None:
    plain, signer = _mav(), _mav(KEY, link_id, stamp)
    plain.seq = signer.seq = seq
    unsigned = bytes(msg.pack(plain))
    signed = bytes(msg.pack(signer))
    assert mavsign.sign_frame(unsigned, KEY, link_id, stamp) == signed
    assert mavsign.strip_signature(signed) == unsigned
    assert mavsign.frame_timestamp(signed) == (link_id, stamp)


def test_pymavlink_accepts_what_rtlctl_signs_and_refuses_a_wrong_key() -> None:
    unsigned = bytes(mavlink.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 40, 9)
                     .pack(_mav()))
    ours = mavsign.sign_frame(unsigned, KEY, 3, mavsign.now_ticks())
    receiver = _mav(KEY, sysid=1)
    receiver.signing.sign_outgoing = False
    msg = receiver.parse_buffer(ours)[0]
    assert msg.get_type() == "PARAM_SET" and receiver.signing.goodsig_count == 1
    wrong = _mav(hashlib.sha256(b"other").digest(), sysid=1)
    wrong.robust_parsing = True
    assert [m.get_type() for m in wrong.parse_buffer(ours) or []] in ([], ["BAD_DATA"])


def test_frames_splits_a_datagram_of_mixed_frames_and_stops_at_garbage() -> None:
    a = bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(_mav()))
    b = bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(_mav(KEY, 1, 5)))
    buf = a + b + a[:5]
    assert [buf[s:e] for s, e in mavsign.frames(buf)] == [a, b]
    assert list(mavsign.frames(b"\x00" + a)) == []


def _signed(stamp: int, link_id: int = 0, key: bytes = KEY, sysid: int = 1) -> bytes:
    msg = mavlink.MAVLink_param_set_message(1, 1, b"RTL_RETURN_ALT", 40, 9)
    return bytes(msg.pack(_mav(key, link_id, stamp, sysid=sysid)))


def test_verifier_drops_unsigned_wrong_key_replayed_and_stale_new_streams() -> None:
    now = mavsign.now_ticks()
    v = mavsign.Verifier(KEY, clock=now)
    assert v.verdict(_signed(now)) == "accepted"
    assert v.verdict(_signed(now)) == "replayed"  # the same frame again
    assert v.verdict(_signed(now - 1)) == "replayed"
    assert v.verdict(_signed(now + 1)) == "accepted"
    assert v.verdict(_signed(now + 2, key=b"x" * 32)) == "bad_signature"
    assert v.verdict(mavsign.strip_signature(_signed(now + 3))) == "unsigned"
    stale = now - mavsign.NEW_STREAM_SLACK - 10
    assert v.verdict(_signed(stale, link_id=9)) == "replayed"  # a capture from an old session
    radio = bytes(mavlink.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7).pack(_mav()))
    assert v.verdict(radio) == "radio"
    assert v.counts == {"accepted": 2, "replayed": 3, "bad_signature": 1, "unsigned": 1,
                        "radio": 1}


def test_a_forged_future_timestamp_does_not_lock_the_stream_out() -> None:
    now = mavsign.now_ticks()
    v = mavsign.Verifier(KEY, clock=now)
    assert v.verdict(_signed(now + 10**9, key=b"y" * 32)) == "bad_signature"
    assert v.verdict(_signed(now + 1)) == "accepted"


def _v1(msg: Any, sysid: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.WIRE_PROTOCOL_VERSION = "1.0"
    return bytes(msg.pack(mav, force_mavlink1=True))


_KINDS = ("accepted", "again", "older", "wrong_key", "unsigned", "radio", "radio_v1", "hb_v1",
          "stale_stream")


@settings(max_examples=150, deadline=None)
@given(kinds=st.lists(st.sampled_from(_KINDS), min_size=1, max_size=12),
       sysids=st.lists(st.integers(1, 4), min_size=12, max_size=12),
       cut=st.integers(0, 20))
def test_filter_is_verdict_and_strip_frame_by_frame(kinds: list[str], sysids: list[int],
                                                    cut: int) -> None:
    """The relay's one-loop datagram filter against verdict() + strip_signature() per frame,
    on pymavlink-signed frames of every kind packed in one datagram (and a truncated tail)."""
    now = mavsign.now_ticks()
    frames, stamp = [], now
    for kind, sysid in zip(kinds, sysids, strict=False):
        stamp += 1
        if kind == "accepted":
            frames.append(_signed(stamp, sysid=sysid))
        elif kind == "again":
            frames.append(frames[-1] if frames else _signed(stamp, sysid=sysid))
        elif kind == "older":
            frames.append(_signed(stamp - 5, sysid=sysid))
        elif kind == "wrong_key":
            frames.append(_signed(stamp, key=b"w" * 32, sysid=sysid))
        elif kind == "unsigned":
            frames.append(mavsign.strip_signature(_signed(stamp, sysid=sysid)))
        elif kind == "radio":
            frames.append(bytes(mavlink.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7)
                                .pack(_mav(sysid=sysid))))
        elif kind == "radio_v1":
            frames.append(_v1(mavlink.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7), sysid))
        elif kind == "hb_v1":
            frames.append(_v1(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), sysid))
        else:
            frames.append(_signed(now - mavsign.NEW_STREAM_SLACK - 99, link_id=5, sysid=sysid))
    datagram = b"".join(frames)
    datagram = datagram[: len(datagram) - cut] if cut < len(frames[-1]) else datagram
    one, per_frame = mavsign.Verifier(KEY, clock=now), mavsign.Verifier(KEY, clock=now)
    signed_ids: set[int] = set()
    unsigned_ids: set[int] = set()
    got = one.filter(datagram, signed_ids, unsigned_ids)
    want, want_signed, want_unsigned = [], set(), set()
    for start, end in mavsign.frames(datagram):
        frame = datagram[start:end]
        verdict = per_frame.verdict(frame)
        if verdict == "accepted":
            want.append(mavsign.strip_signature(frame))
            want_signed.add(frame[5])
        elif verdict == "radio":
            want.append(frame)
        elif verdict == "unsigned":
            want_unsigned.add(mavsign.source(frame)[0])
    assert got == b"".join(want)
    assert one.counts == per_frame.counts and one.streams == per_frame.streams
    assert one.clock == per_frame.clock
    assert (signed_ids, unsigned_ids) == (want_signed, want_unsigned)


# ---------------------------------------------------------------- keys


def test_passphrase_is_sha256_as_mavproxy_and_hex_is_the_key_itself() -> None:
    assert key_from_text("correct horse").secret == hashlib.sha256(b"correct horse").digest()
    assert key_from_text(KEY.hex()).secret == KEY
    assert key_from_text(KEY.hex().upper()).secret == KEY
    with pytest.raises(UsageError):
        key_from_text("  ")


def test_a_key_never_shows_itself() -> None:
    key = key_from_text("correct horse")
    for shown in (repr(key), str(key), f"{key}", json.dumps({"k": key}, default=str)):
        assert "correct" not in shown and KEY.hex() not in shown and key.secret.hex() not in shown


def test_key_file_readable_by_others_is_refused_with_the_fix(tmp_path: Path) -> None:
    path = tmp_path / "key"
    path.write_text("correct horse\n")
    path.chmod(0o644)
    with pytest.raises(UsageError, match=r"chmod 600") as exc:
        key_from_file(str(path))
    assert "correct horse" not in exc.value.message
    path.chmod(0o600)
    assert key_from_file(str(path)) == key_from_text("correct horse")
    with pytest.raises(UsageError, match="--signing-key-file"):
        key_from_file(str(tmp_path / "missing"))


def test_both_a_key_and_a_key_file_is_an_error(tmp_path: Path) -> None:
    try:
        signingkey.choose_text("a")
        signingkey.choose_file(str(tmp_path / "k"))
        with pytest.raises(UsageError, match="pass one"):
            signingkey.active()
    finally:
        signingkey.choose_text(None)
        signingkey.choose_file(None)
    assert signingkey.active() is None


def test_the_zero_key_is_recognised() -> None:
    assert SigningKey(bytes(32)).is_zero and not SigningKey(KEY).is_zero


# ---------------------------------------------------------------- the signing clock


def test_clock_survives_a_restart_and_a_wall_clock_step_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    first = SigningClock()
    stamps = [first.next() for _ in range(100)]
    assert stamps == sorted(set(stamps))
    assert first.path == tmp_path / "rtlctl" / "signing.json"
    monkeypatch.setattr(clock_mod, "now_ticks", lambda: stamps[0] - 10 * RESERVE_TICKS)
    second = SigningClock()
    assert second.next() > stamps[-1]  # the wall clock went back an hour: still newer
    assert second.link_id == (first.link_id + 1) % 256
    assert KEY.hex() not in first.path.read_text()


def test_clock_reserves_ahead_before_it_runs_out(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    now = [mavsign.now_ticks()]
    monkeypatch.setattr(clock_mod, "now_ticks", lambda: now[0])
    clock = SigningClock()
    now[0] += 3 * RESERVE_TICKS
    latest = clock.next()
    stored = json.loads(clock.path.read_text())["reserved_until"]
    assert stored > latest
