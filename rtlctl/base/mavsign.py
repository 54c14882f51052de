"""MAVLink 2 message signing on raw frames: sign, verify, strip — shared by the relay and the sim.

The signature is the first 48 bits of SHA-256(key + frame up to and including the link id and
timestamp), the timestamp counts 10 µs since 2015-01-01 (the MAVLink signing spec; pymavlink's
`MAVLink_message.sign_packet` and `MAVLink.check_signature` are the reference, cross-checked byte
for byte in tests/test_signing_wire.py). Frames are handled as bytes, never decoded, so a
message id rtlctl has no definition for is signed and checked like any other.

Setting or clearing the "signed" incompat flag changes the frame's CRC, which covers the header.
X.25 CRC is affine, so the change is a fixed XOR that depends only on the payload length: no
CRC_EXTRA table (no dialect) is needed to sign a frame MAVSDK packed.
"""

from __future__ import annotations

import hashlib
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

STX_V2 = 0xFD
STX_V1 = 0xFE
IFLAG_SIGNED = 0x01
HEADER_V2 = 10
HEADER_V1 = 6
SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6)
EPOCH_2015_S = 1_420_070_400
TICKS_PER_S = 100_000  # 10 µs units
NEW_STREAM_SLACK = 60 * TICKS_PER_S  # a new stream may start at most a minute behind our clock
# Unsigned messages a signing autopilot still accepts, because radios inject them (ArduPilot's
# accept_unsigned_callback): RADIO_STATUS, RADIO.
UNSIGNED_ALLOWED = frozenset({109, 166})


def _crc_zero_init(data: bytes) -> int:
    crc = 0
    for byte in data:
        tmp = byte ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


# CRC change from flipping the signed flag, by payload length: the CRC runs over header bytes
# 1..9 (the flag is the second), the payload and CRC_EXTRA.
def _flag_crc_deltas() -> tuple[int, ...]:
    """One CRC step per payload length (the bytes after the flag are zeros in the delta), not
    one whole CRC each: this table is built at import, before `rtlctl return` can connect."""
    crc = _crc_zero_init(bytes([0, IFLAG_SIGNED]) + bytes(8))
    deltas = [crc]
    for _ in range(255):
        tmp = crc & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
        deltas.append(crc)
    return tuple(deltas)


_FLAG_CRC_DELTA = _flag_crc_deltas()


_FLAGS_CLEARED = tuple(bytes([f & ~IFLAG_SIGNED]) for f in range(256))
_FLAGS_SET = tuple(bytes([f | IFLAG_SIGNED]) for f in range(256))
_LINK_IDS = tuple(bytes([i]) for i in range(256))


def now_ticks(now_s: float | None = None) -> int:
    """The signing clock: 10 µs units since 2015-01-01 (never negative)."""
    wall = time.time() if now_s is None else now_s
    return max(0, int((wall - EPOCH_2015_S) * TICKS_PER_S))


def frames(buf: bytes) -> Iterator[tuple[int, int]]:
    """(start, end) of each whole MAVLink frame in a datagram; stops at the first byte that does
    not start one or at a truncated frame (a radio would lose such a datagram too)."""
    i, n = 0, len(buf)
    while i < n:
        stx = buf[i]
        if stx == STX_V2 and i + HEADER_V2 <= n:
            end = i + HEADER_V2 + buf[i + 1] + 2
            if buf[i + 2] & IFLAG_SIGNED:
                end += SIGNATURE_LEN
        elif stx == STX_V1 and i + HEADER_V1 <= n:
            end = i + HEADER_V1 + buf[i + 1] + 2
        else:
            return
        if end > n:
            return
        yield i, end
        i = end


def is_signed(frame: bytes) -> bool:
    return frame[0] == STX_V2 and bool(frame[2] & IFLAG_SIGNED)


def source(frame: bytes) -> tuple[int, int, int]:
    """(system id, component id, message id) from a v1 or v2 header."""
    if frame[0] == STX_V2:
        return frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16
    return frame[3], frame[4], frame[5]


def signature(key: bytes, signed_part: bytes) -> bytes:
    return hashlib.sha256(key + signed_part).digest()[:6]


def sign_frame(frame: bytes, key: bytes, link_id: int, timestamp: int) -> bytes:
    """An unsigned MAVLink 2 frame, signed (flag set, CRC fixed, 13 bytes appended).

    One join of slices and table lookups and one SHA-256: the relay signs every frame MAVSDK
    sends with it, so no bytearray, struct or intermediate copy per frame."""
    length = frame[1]
    crc_at = HEADER_V2 + length
    crc = (frame[crc_at] | frame[crc_at + 1] << 8) ^ _FLAG_CRC_DELTA[length]
    stamp = (timestamp & 0xFFFF_FFFF_FFFF).to_bytes(6, "little")
    signed_part = b"".join((frame[:2], _FLAGS_SET[frame[2]], frame[3:crc_at],
                            crc.to_bytes(2, "little"), _LINK_IDS[link_id], stamp))
    return signed_part + hashlib.sha256(key + signed_part).digest()[:6]


def strip_signature(frame: bytes) -> bytes:
    """A signed frame as the unsigned frame it wraps (what a parser without signing expects)."""
    crc_at = HEADER_V2 + frame[1]
    crc = (frame[crc_at] | frame[crc_at + 1] << 8) ^ _FLAG_CRC_DELTA[frame[1]]
    return b"".join((frame[:2], _FLAGS_CLEARED[frame[2]], frame[3:crc_at],
                     crc.to_bytes(2, "little")))


def frame_timestamp(frame: bytes) -> tuple[int, int]:
    """(link id, timestamp) of a signed frame."""
    tail = frame[-SIGNATURE_LEN:]
    return tail[0], int.from_bytes(tail[1:7], "little")


PASSING = frozenset({"accepted", "radio"})


@dataclass
class Verifier:
    """Accepts only frames signed with `key` and newer than the last from their stream.

    The signature is checked before the timestamp is remembered, so a forged frame with a
    far-future timestamp cannot lock a real stream out (pymavlink checks the other way round).
    `counts` holds "accepted", "radio" (unsigned RADIO_STATUS, which passes), "unsigned",
    "bad_signature" and "replayed".
    """

    key: bytes
    clock: int = 0  # our own signing clock: a new stream more than a minute behind it is old
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)

    def verdict(self, frame: bytes) -> str:
        """"accepted", "radio" (both pass) or why the frame is dropped; counted either way.
        One function on purpose: the relay runs it for every frame from the link."""
        if frame[0] == STX_V2 and frame[2] & IFLAG_SIGNED:
            if hashlib.sha256(self.key + frame[:-6]).digest()[:6] != frame[-6:]:
                result = "bad_signature"
            else:
                stamp = int.from_bytes(frame[-12:-6], "little")
                stream = (frame[5], frame[6], frame[-13])
                last = self.streams.get(stream)
                if (stamp <= last) if last is not None else (stamp + NEW_STREAM_SLACK < self.clock):
                    result = "replayed"
                else:
                    self.streams[stream] = stamp
                    if stamp > self.clock:
                        self.clock = stamp
                    result = "accepted"
        else:
            result = "radio" if source(frame)[2] in UNSIGNED_ALLOWED else "unsigned"
        self.counts[result] += 1
        return result

    def filter(self, data: bytes, signed_ids: set[int], unsigned_ids: set[int],
               on_accepted: Callable[[bytes], object] | None = None) -> bytes:
        """What of a datagram passes, signatures taken off: verdict() and strip_signature() frame
        by frame, in one loop over the datagram — no generator, slice per frame or call per
        frame — because the relay runs it on every datagram from the link, and a telemetry
        datagram packs a dozen frames. Adds each accepted frame's system id to `signed_ids`, each
        dropped unsigned one's to `unsigned_ids`, and hands each accepted frame (still signed) to
        `on_accepted`; counts as verdict() does."""
        out: list[bytes] = []
        key, streams, counts, sha = self.key, self.streams, self.counts, hashlib.sha256
        accepted = 0
        i, n = 0, len(data)
        while i < n:
            stx = data[i]
            if stx == STX_V2 and i + HEADER_V2 <= n:
                length, flags = data[i + 1], data[i + 2]
                crc_at = i + HEADER_V2 + length
                end = crc_at + 2
                if flags & IFLAG_SIGNED:
                    end += SIGNATURE_LEN
                    if end > n:
                        break
                    if sha(key + data[i : end - 6]).digest()[:6] != data[end - 6 : end]:
                        counts["bad_signature"] += 1
                    else:
                        stamp = int.from_bytes(data[end - 12 : end - 6], "little")
                        stream = (data[i + 5], data[i + 6], data[end - 13])
                        last = streams.get(stream)
                        if (stamp <= last) if last is not None else (
                            stamp + NEW_STREAM_SLACK < self.clock
                        ):
                            counts["replayed"] += 1
                        else:
                            streams[stream] = stamp
                            if stamp > self.clock:
                                self.clock = stamp
                            accepted += 1
                            signed_ids.add(data[i + 5])
                            if on_accepted is not None:
                                on_accepted(data[i:end])
                            crc = (data[crc_at] | data[crc_at + 1] << 8) ^ _FLAG_CRC_DELTA[length]
                            out += (data[i : i + 2], _FLAGS_CLEARED[flags], data[i + 3 : crc_at],
                                    crc.to_bytes(2, "little"))
                    i = end
                    continue
                if end > n:
                    break
                msg_id, sysid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16, data[i + 5]
            elif stx == STX_V1 and i + HEADER_V1 <= n:
                end = i + HEADER_V1 + data[i + 1] + 2
                if end > n:
                    break
                msg_id, sysid = data[i + 5], data[i + 3]
            else:
                break
            if msg_id in UNSIGNED_ALLOWED:
                counts["radio"] += 1
                out.append(data[i:end])
            else:
                counts["unsigned"] += 1
                unsigned_ids.add(sysid)
            i = end
        if accepted:
            counts["accepted"] += accepted
        return b"".join(out)
