"""Two sources on one system id, told by MAVLink's sequence numbers: evidence rate cannot fake.

Every MAVLink sender numbers its frames 0..255 on each link, one up per frame (a lost frame is a
gap, never a step back). So, per (system id, component id):

- the same frame twice — same sequence number, message and payload — is one vehicle heard over
  two routes (a router forwarding it twice, redundant radios): a copy, dropped and otherwise
  ignored (`heard` returns False);
- one counter, however fast (a SITL at 4x sends HEARTBEAT 4 times a second), is one source;
- two counters interleaved — frames that each continue their own count, switching back and
  forth — are two senders. When the second one streams messages of its own, they are two
  vehicles: refuse. When it is sparse or repeats many of the first one's payloads it may be
  one autopilot speaking on two of its MAVLink links (PX4 numbers each link apart) — or two
  identical vehicles idle on the ground, whose HEARTBEAT and status messages are byte-equal:
  payloads cannot tell those apart, so the sequence numbers stay undecided and the boot clock
  (base/duplicates.py) decides, as it does after a reboot.

The relay (vehicle/signing/relay.py) sees every frame of a UDP or serial link and feeds this;
per frame it costs a slice, a hash and a few dict operations (PX4's API link: ~500 frames/s).
Pure: no sockets, no clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum

from rtlctl.base import mavsign

MAX_GAP = 32  # frames a sender's counter may skip (loss, other components on its link)
MAX_TRACKS = 4  # counters remembered per (sysid, compid); the least recent is forgotten
STALE_FRAMES = 128  # a counter not continued for this many frames of its id is forgotten
MIN_TRACK_FRAMES = 3  # a counter this long before a switch to or from it counts
MIN_SWITCHES = 6  # back and forth between two counters three times: two senders ...
MIN_SECOND_FRAMES = 5  # ... the second one this long ...
NOT_ECHOED = 0.25  # ... with fewer than this share of its payloads also on the other counter
MIN_FRAMES = 20  # frames of a system id before one counter means one sender (and, in
# discovery, MIN_SEQ_SPAN_S of listening: a second sender streaming at 10 Hz shows by then)
MEMORY = 1024  # recent frames (and payloads) a copy (an echo) is matched against

FrameKey = tuple[int, int, int, int, int]  # sysid, compid, seq, msgid, payload hash


class Verdict(Enum):
    ONE = "one"  # one counter (copies dropped), never a second
    TWO = "two"  # two independent senders with different messages: two vehicles


@dataclass(eq=False)
class _Track:
    """One sender's counter: the last sequence number it sent."""

    last_seq: int
    frames: int = 1
    used: int = 0  # when last extended (the source's frame count then)
    echoed: int = 0  # its frames whose payload another counter also carried


@dataclass
class _Source:
    """One (sysid, compid): its counters, and how often frames switched between them."""

    tracks: list[_Track] = field(default_factory=list)
    current: _Track | None = None
    frames: int = 0
    switches: int = 0
    starts: int = 0  # counters begun while another was still going

    def assign(self, seq: int) -> _Track:
        """The counter this frame continues (the nearest one behind it; on a tie the one
        continued last), else a new one."""
        if self.tracks and self.frames - min(t.used for t in self.tracks) > STALE_FRAMES:
            self.tracks = [t for t in self.tracks if self.frames - t.used <= STALE_FRAMES]
        best: _Track | None = None
        best_gap = MAX_GAP + 1
        for track in self.tracks:
            gap = (seq - track.last_seq) & 0xFF
            if gap > 0 and (gap < best_gap or (
                    gap == best_gap and best is not None and track.used > best.used)):
                best, best_gap = track, gap
        if best is None:
            best = _Track(seq)
            self.starts += 1 if self.tracks else 0
            self.tracks.append(best)
            if len(self.tracks) > MAX_TRACKS:
                self.tracks.remove(min(self.tracks, key=lambda t: t.used))
        else:
            best.last_seq = seq
            best.frames += 1
        self.frames += 1
        best.used = self.frames
        previous, self.current = self.current, best
        if (previous is not None and previous is not best and previous in self.tracks
                and previous.frames >= MIN_TRACK_FRAMES and best.frames >= MIN_TRACK_FRAMES):
            self.switches += 1
        return best


def frame_key(frame: bytes) -> FrameKey | None:
    """(sysid, compid, seq, msgid, hash of the payload) of one whole v1 or v2 frame."""
    if frame[0] == mavsign.STX_V2 and len(frame) >= mavsign.HEADER_V2 + 2:
        end = mavsign.HEADER_V2 + frame[1]
        return (frame[5], frame[6], frame[4], frame[7] | frame[8] << 8 | frame[9] << 16,
                hash(frame[mavsign.HEADER_V2:end]))
    if frame[0] == mavsign.STX_V1 and len(frame) >= mavsign.HEADER_V1 + 2:
        end = mavsign.HEADER_V1 + frame[1]
        return frame[3], frame[4], frame[2], frame[5], hash(frame[mavsign.HEADER_V1:end])
    return None


class SeqEvidence:
    """What the sequence numbers of one link said, per system id."""

    def __init__(self) -> None:
        self.sources: dict[tuple[int, int], _Source] = {}
        self.copies = 0
        self._seen: set[FrameKey] = set()
        self._seen_order: deque[FrameKey] = deque()
        self._payloads: dict[tuple[int, int, int, int], _Track] = {}
        self._payload_order: deque[tuple[int, int, int, int]] = deque()

    def heard_frame(self, frame: bytes) -> bool:
        """One frame from the link; False when it is a copy of one just heard (drop it)."""
        key = frame_key(frame)
        return True if key is None else self.heard(*key)

    def heard(self, sysid: int, compid: int, seq: int, msgid: int, payload: int) -> bool:
        key = (sysid, compid, seq, msgid, payload)
        if key in self._seen:
            self.copies += 1
            return False
        self._seen.add(key)
        self._seen_order.append(key)
        if len(self._seen_order) > MEMORY:
            self._seen.discard(self._seen_order.popleft())
        source = self.sources.get((sysid, compid))
        if source is None:
            source = self.sources[(sysid, compid)] = _Source()
        track = source.assign(seq)
        content = (sysid, compid, msgid, payload)
        first = self._payloads.get(content)
        if first is None:
            self._payloads[content] = track
            self._payload_order.append(content)
            if len(self._payload_order) > MEMORY:
                self._payloads.pop(self._payload_order.popleft(), None)
        elif first is not track:
            track.echoed += 1
            first.echoed += 1
        return True

    def _of(self, sysid: int) -> list[_Source]:
        # One copy first (atomic): the signing relay's thread may add a source meanwhile.
        return [s for (sid, _c), s in list(self.sources.items()) if sid == sysid]

    def verdict(self, sysid: int) -> Verdict | None:
        """ONE or TWO for `sysid`; None while undecided: too few frames, a second counter too
        short to judge, a switch or a few (one sender never switches; two senders switch
        every few frames). Undecided leaves the verdict to the boot clock (base/duplicates.py),
        which also knows a reboot."""
        sources = self._of(sysid)
        if not sources:
            return None
        if any(_two(s) for s in sources):
            return Verdict.TWO
        if sum(s.frames for s in sources) < MIN_FRAMES:
            return None
        if all(s.switches == 0 and s.starts == 0 for s in sources):
            return Verdict.ONE  # one counter, never a second
        return None  # a reboot, a sparse or an echoing second counter: the boot clock says

    def cause(self, sysid: int) -> str | None:
        """The evidence, in words, when two vehicles send as `sysid`; None otherwise."""
        if self.verdict(sysid) is not Verdict.TWO:
            return None
        worst = max((s for s in self._of(sysid) if _two(s)), key=lambda s: s.switches)
        return (
            "its messages are numbered by two separate MAVLink sequence counters (every "
            f"vehicle numbers its own), interleaved {worst.switches} times in {worst.frames} "
            "messages with different contents — not one vehicle heard twice")


def _others(source: _Source) -> list[_Track]:
    """Every counter but the longest."""
    return sorted(source.tracks, key=lambda t: t.frames, reverse=True)[1:]


def _two(source: _Source) -> bool:
    """Two counters switching back and forth, the second streaming its own messages (a sparse
    or echoing second counter is an autopilot's other link: its replies, its copies)."""
    return source.switches >= MIN_SWITCHES and any(
        t.frames >= MIN_SECOND_FRAMES and t.echoed < NOT_ECHOED * t.frames
        for t in _others(source))

