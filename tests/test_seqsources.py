"""Issue 20 §6, the pure rule: MAVLink sequence numbers tell one vehicle heard twice from two
vehicles on one system id (rtlctl/base/seqsources.py), whatever the rate.

Streams are (seq, msgid, payload) lists as one sender numbers them: one up per frame, a lost
frame a gap. The relay feeds every frame of a UDP or serial link through `SeqEvidence.heard`.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.seqsources import (
    MAX_GAP,
    MIN_FRAMES,
    MIN_SWITCHES,
    SeqEvidence,
    Verdict,
    frame_key,
)

pytestmark = pytest.mark.timeout(120)

HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT = 0, 30, 33
Frame = tuple[int, int, int]  # seq, msgid, payload hash


def _stream(n: int, start: int = 0, losses: list[int] | None = None, tag: int = 0) -> list[Frame]:
    """One sender's `n` frames: a counter from `start`, `losses[i]` frames lost before frame i;
    payloads unique to the sender (`tag`) and the frame."""
    out, seq = [], start
    for i in range(n):
        seq = (seq + (losses[i] if losses else 0)) & 0xFF
        msgid = HEARTBEAT if i % 25 == 0 else (ATTITUDE if i % 2 else GLOBAL_POSITION_INT)
        out.append((seq, msgid, hash((tag, i))))
        seq = (seq + 1) & 0xFF
    return out


def _feed(evidence: SeqEvidence, frames: list[Frame], sysid: int = 1) -> int:
    return sum(evidence.heard(sysid, 1, seq, msgid, payload) for seq, msgid, payload in frames)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(MIN_FRAMES, 300), start=st.integers(0, 255),
       losses=st.lists(st.integers(0, 3), min_size=300, max_size=300),
       jitter=st.lists(st.floats(0.0, 20.0), min_size=300, max_size=300))
def test_one_stream_heard_twice_with_jitter_is_one_source_and_each_frame_passes_once(
        n: int, start: int, losses: list[int], jitter: list[float]) -> None:
    """A router forwarding every frame twice, the second route up to 20 frames late: one
    source, and every frame reaches MAVSDK once (the copies are dropped)."""
    frames = _stream(n, start, losses)
    arrivals = sorted([(float(i), 0, f) for i, f in enumerate(frames)]
                      + [(i + jitter[i], 1, f) for i, f in enumerate(frames)])
    evidence = SeqEvidence()
    passed = _feed(evidence, [f for _t, _route, f in arrivals])
    assert passed == n and evidence.copies == n
    assert evidence.verdict(1) is Verdict.ONE and evidence.cause(1) is None


@settings(max_examples=80, deadline=None)
@given(start_a=st.integers(0, 255), start_b=st.integers(0, 255),
       runs=st.lists(st.integers(1, 8), min_size=16, max_size=40))
def test_two_independent_counters_interleaved_are_two_sources(
        start_a: int, start_b: int, runs: list[int]) -> None:
    """Two vehicles on one id, each numbering its own frames, their frames interleaved in runs
    (each run one vehicle's): two sources, named by the sequence numbers — wherever the
    numbers can tell them apart. Two counters running within MAX_GAP of each other (say one
    at 248 that wraps onto the other's 0) look like one counter at every switch; there the
    verdict may stay undecided (the boot clock decides), but it is never ONE."""
    total = sum(runs)
    a, b = iter(_stream(total, start_a, tag=1)), iter(_stream(total, start_b, tag=2))
    frames = [next(a if k % 2 == 0 else b) for k, run in enumerate(runs) for _ in range(run)]
    evidence = SeqEvidence()
    _feed(evidence, frames)
    if _telling_switches(runs, start_a, start_b) >= 2 * MIN_SWITCHES:
        assert evidence.verdict(1) is Verdict.TWO
    else:
        assert evidence.verdict(1) is not Verdict.ONE
        return
    cause = evidence.cause(1)
    assert cause is not None and "two separate MAVLink sequence counters" in cause
    assert "not one vehicle heard twice" in cause


def _telling_switches(runs: list[int], start_a: int, start_b: int) -> int:
    """Switches between the two counters where the incoming one's number is not within
    MAX_GAP ahead of (or equal to) the other's last: those the numbers can tell."""
    last = [start_a - 1, start_b - 1]
    telling = 0
    for k, run in enumerate(runs):
        me, other = k % 2, 1 - k % 2
        if k and not 0 <= (last[me] + 1 - last[other]) % 256 <= MAX_GAP:
            telling += 1
        last[me] += run
    return telling


def test_one_px4_at_four_heartbeats_a_second_is_one_source() -> None:
    """PX4 SITL at speed factor 4: a HEARTBEAT every 0.25 s among ~125 other frames a quarter
    second, one counter (with a lost frame now and then): one source, however fast."""
    frames: list[Frame] = []
    seq = 17
    for i in range(2000):
        if i % 97 == 0:
            seq = (seq + 1) & 0xFF  # one frame lost
        frames.append((seq, HEARTBEAT if i % 125 == 0 else ATTITUDE, hash(i)))
        seq = (seq + 1) & 0xFF
    evidence = SeqEvidence()
    assert _feed(evidence, frames) == len(frames)
    assert evidence.verdict(1) is Verdict.ONE and evidence.cause(1) is None


def test_a_reboot_starts_a_new_counter_and_is_never_two_sources() -> None:
    """A new counter after the old one ended is a reboot (or a long loss), not a second
    vehicle; the sequence numbers leave it to the boot clock, which tells a reboot."""
    evidence = SeqEvidence()
    _feed(evidence, _stream(120, 200, tag=1) + _stream(120, 0, tag=2))
    assert evidence.verdict(1) is not Verdict.TWO and evidence.cause(1) is None


def test_a_second_counter_just_begun_is_not_yet_one_source() -> None:
    """Two vehicles, the second heard for three frames only: never "one" (that would
    overrule the boot clock), whatever came before."""
    a, b = _stream(60, 0, tag=1), _stream(3, 128, tag=2)
    evidence = SeqEvidence()
    _feed(evidence, a + b)
    assert evidence.verdict(1) is None


def test_one_autopilot_on_two_of_its_links_is_never_two_sources() -> None:
    """PX4 numbers each of its MAVLink links apart: two counters, but the same messages echoed
    between them (two telemetry ports through one router) — not refused by the sequence
    numbers; the boot clock (one clock, copies) decides."""
    link_a = _stream(150, 10)
    link_b = [((seq + 90) & 0xFF, msgid, payload) for seq, msgid, payload in link_a]
    frames = [f for pair in zip(link_a, link_b, strict=True) for f in pair]
    evidence = SeqEvidence()
    _feed(evidence, frames)
    assert evidence.verdict(1) is None


@settings(max_examples=60, deadline=None)
@given(start_a=st.integers(0, 255), offset=st.integers(1, 255),
       runs=st.lists(st.integers(1, 8), min_size=2, max_size=40),
       shared=st.lists(st.booleans(), min_size=320, max_size=320))
def test_two_vehicles_are_never_one_source_even_with_equal_messages(
        start_a: int, offset: int, runs: list[int], shared: list[bool]) -> None:
    """Two identical vehicles idle on the ground: any share of their messages equal
    (HEARTBEAT, status), the rest their own. Never "one source": at worst undecided, which
    leaves the verdict to the boot clock. (Their counters differ: two senders whose every
    frame is byte-equal, counter included, are indistinguishable by any evidence.)"""
    total = sum(runs)
    start_b = (start_a + offset) & 0xFF
    a = _stream(total, start_a, tag=1)
    b = [(seq, msgid, a[i][2] if shared[i] else payload)
         for i, (seq, msgid, payload) in enumerate(_stream(total, start_b, tag=2))]
    ia, ib = iter(a), iter(b)
    frames = [next(ia if k % 2 == 0 else ib) for k, run in enumerate(runs) for _ in range(run)]
    evidence = SeqEvidence()
    _feed(evidence, frames)
    assert evidence.verdict(1) is not Verdict.ONE


def test_too_few_frames_say_nothing_and_other_ids_are_apart() -> None:
    evidence = SeqEvidence()
    _feed(evidence, _stream(MIN_FRAMES - 1))
    assert evidence.verdict(1) is None and evidence.verdict(2) is None
    _feed(evidence, _stream(200, 5, tag=7), sysid=2)
    assert evidence.verdict(2) is Verdict.ONE


def test_frame_key_reads_v1_and_v2_headers() -> None:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    mav.seq = 42
    v2 = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    key = frame_key(v2)
    assert key is not None and key[:4] == (7, 1, 42, HEARTBEAT)
    v1 = bytes([0xFE, 9, 5, 7, 1, 0]) + v2[10:19] + b"\x00\x00"
    key1 = frame_key(v1)
    assert key1 is not None and key1[:4] == (7, 1, 5, HEARTBEAT)
    assert frame_key(b"\x00junk") is None


def test_the_relay_drops_a_copy_from_a_datagram_and_keeps_the_rest() -> None:
    from pymavlink.dialects.v20 import common as mavlink

    from rtlctl.vehicle.signing.relay import SigningRelay

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    one = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    two = mav.attitude_encode(1000, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav)
    relay = SigningRelay(None)
    assert relay._note(one) == one
    assert relay._note(one + two) == two  # the HEARTBEAT was heard already (another route)
    assert relay._note(two) == b"" and relay.sequences.copies == 2
