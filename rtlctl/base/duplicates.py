"""Two sources claiming one system id: told from the vehicle's own clock, before any command.

Two vehicles both set to sysid 1 merge into one "system" in MAVSDK: position and mode flip
between them and every command reaches both. A single autopilot's boot clock (`time_boot_ms` in
ATTITUDE and GLOBAL_POSITION_INT, streamed at 10 Hz or more) only moves forward, so a second
source shows up within a second as the clock stepping back or repeating. One step back is
allowed (a reboot resets the clock); two or more, or one followed by a clock above where it
stepped back from, are a verdict.

What is NOT a second vehicle (issue 20):
- A faster clock. PX4 SITL at PX4_SIM_SPEED_FACTOR N runs its boot clock N times faster and
  sends HEARTBEAT N times a wall second: still one HEARTBEAT per second *of its own clock*. So
  the HEARTBEAT gaps are measured against the boot clock's own speed (`clock_speed`), never
  against wall time: rate alone can no longer fake a second source.
- One vehicle heard over two links (redundant radios through a router): every message comes
  twice, the same clock with the same payload. A repeat with the same payload is a copy
  (`_Clock.copies`), not a step back; the clock of one vehicle heard twice still only moves
  forward, and the doubled HEARTBEATs are explained by the copies. MAVLink's per-link sequence
  numbers say it first where rtlctl's relay sees the frames (UDP, serial: base/seqsources.py);
  this boot-clock evidence decides where they do not (TCP) or leave it undecided.

The blind spot: two autopilots booted within one message period of each other whose messages
also arrive in that order read as one faster source; their HEARTBEATs then come twice per
second of that clock, which the clock-scaled gaps catch.

Pure: `SourceWatch` is fed what was heard and says what it concluded.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

CLOCK_STREAMS = ("ATTITUDE", "GLOBAL_POSITION_INT")
MIN_CLOCK_REGRESSIONS = 2  # one is a reboot
SHORT_HEARTBEAT_GAP_S = 0.4  # PX4 sends 1 Hz; two sources interleave or coincide
MIN_SHORT_GAPS = 2
# Evidence enough to say "one source": two interleaved sources show a reversal (A B A, or
# A B A B) and a loop shows two repeats (x A A B B) within any five messages of one stream.
MIN_COPIES = 2  # a loop or two radios repeat every message; one repeat may be chance
MIN_SPEED_SPAN_S = 0.15  # of wall time before the clock's speed is measured
MIN_STREAM_SAMPLES = 5
MIN_CLOCK_SAMPLES = 8  # over every clock stream


COPY_MEMORY = 32  # recent (clock, payload) pairs per stream a copy is matched against


@dataclass
class _Clock:
    copies: int = 0  # the same clock with the same payload again: one message heard twice
    recent: list[tuple[int, str]] = field(default_factory=list)
    first: tuple[float, int] | None = None  # (arrival s, clock ms) of the first sample
    latest: tuple[float, int] | None = None  # (arrival s, highest clock ms so far)
    last_ms: int | None = None
    high_ms: int | None = None  # the highest clock heard
    back_from_ms: int | None = None  # the highest clock before a step back not yet explained
    samples: int = 0
    regressions: int = 0  # steps back or repeats
    reversals: int = 0  # stepped back, then forward past where it stepped back from
    pending: bool = False  # the last message repeated or stepped back: wait for the next

    def copy_of_recent(self, t_ms: int, payload: str | None) -> bool:
        """Whether this message was heard before (a second route); remembers it if not."""
        if payload is None:
            return False
        key = (t_ms, payload)
        if key in self.recent:
            self.copies += 1
            return True
        self.recent.append(key)
        del self.recent[:-COPY_MEMORY]
        return False

    def timed(self, arrival_s: float | None, t_ms: int) -> None:
        if arrival_s is None:
            return
        if self.first is None:
            self.first = (arrival_s, t_ms)
        if self.latest is None or t_ms >= self.latest[1]:
            self.latest = (arrival_s, t_ms)

    def speed(self) -> float | None:
        """Boot-clock seconds per wall second over what was heard (None: too little)."""
        if self.first is None or self.latest is None:
            return None
        wall_s = self.latest[0] - self.first[0]
        boot_s = (self.latest[1] - self.first[1]) / 1000.0
        if wall_s < MIN_SPEED_SPAN_S or boot_s <= 0:
            return None
        return boot_s / wall_s

    def add(self, t_ms: int) -> None:
        self.pending = False
        if self.last_ms is not None and t_ms <= self.last_ms:
            self.regressions += 1
            self.pending = True
            if t_ms < self.last_ms and self.back_from_ms is None:
                self.back_from_ms = self.high_ms
        elif self.back_from_ms is not None:
            if t_ms > self.back_from_ms:
                self.reversals += 1
                self.back_from_ms = None
            else:
                self.pending = True  # still below where it stepped back from: a reboot, or not
        self.last_ms = t_ms
        self.high_ms = t_ms if self.high_ms is None else max(self.high_ms, t_ms)
        self.samples += 1


@dataclass
class SourceWatch:
    """What one system id sounded like over the settle window.

    A step back alone may be a reboot; a reboot never climbs back above the clock it left
    within the window, so a step back followed by a clock above the old high (a reversal) is
    two clocks — two vehicles. A repeated clock is weaker (ArduPilot stamps messages with the
    millisecond they leave, so two can share one); two repeats are a loop's copies.
    """

    sysid: int
    clocks: dict[str, _Clock] = field(default_factory=dict)
    heartbeat_times_s: list[float] = field(default_factory=list)

    def clock_sample(self, stream: str, time_boot_ms: int, payload: str | None = None,
                     arrival_s: float | None = None) -> None:
        """One message of a clock stream; `payload` (its fields) tells a copy heard over a
        second route from a message of a second source, `arrival_s` gives the clock's speed."""
        clock = self.clocks.setdefault(stream, _Clock())
        if clock.copy_of_recent(time_boot_ms, payload):
            return
        clock.timed(arrival_s, time_boot_ms)
        clock.add(time_boot_ms)

    def copies(self) -> int:
        return sum(c.copies for c in self.clocks.values())

    def clock_speed(self) -> float:
        """How fast the boot clock runs against wall time (1 for a real autopilot, N for SITL
        at speed factor N); 1 when not measured."""
        speeds = [v for c in self.clocks.values() if (v := c.speed()) is not None]
        return max(1.0, max(speeds)) if speeds else 1.0

    def judged(self) -> bool:
        """Enough of the boot clock heard for `cause()` to mean something: a second source
        alongside would have shown by now. Never while a step back or repeat is unexplained
        (a reboot, then, stays unjudged and the listen falls back to its full length)."""
        clocks = list(self.clocks.values())
        if not clocks:
            return False
        if self.cause() is not None:
            return True  # a verdict: nothing more to hear
        if any(c.pending for c in clocks):
            return False
        samples = [c.samples for c in clocks]
        return max(samples) >= MIN_STREAM_SAMPLES and sum(samples) >= MIN_CLOCK_SAMPLES

    def heartbeat(self, time_s: float) -> None:
        self.heartbeat_times_s.append(time_s)

    def short_gap_s(self) -> float:
        """A gap this short between two HEARTBEATs is not one autopilot's: 0.4 s of its own
        boot clock, in wall time."""
        return SHORT_HEARTBEAT_GAP_S / self.clock_speed()

    def short_heartbeat_gaps(self) -> int:
        if self.copies() >= MIN_COPIES:
            return 0  # every message comes twice: so does the HEARTBEAT
        times = sorted(self.heartbeat_times_s)
        limit = self.short_gap_s()
        return sum(1 for a, b in itertools.pairwise(times) if b - a < limit)

    def cause(self) -> str | None:
        """None if one source; else the evidence, in words, for the error line."""
        evidence = []
        for stream, clock in sorted(self.clocks.items()):
            if clock.regressions >= MIN_CLOCK_REGRESSIONS or clock.reversals:
                evidence.append(
                    f"its {stream} boot clock went back or repeated {clock.regressions} times in "
                    f"{clock.samples} messages"
                )
        gaps = self.short_heartbeat_gaps()
        if gaps >= MIN_SHORT_GAPS:
            speed = self.clock_speed()
            runs = "" if speed == 1.0 else f" (its boot clock runs {speed:.1f}x)"
            evidence.append(
                f"{len(self.heartbeat_times_s)} HEARTBEATs came with {gaps} gaps under "
                f"{self.short_gap_s():.2g} s (one autopilot sends one per second of its own "
                f"clock{runs})"
            )
        if not evidence:
            return None
        return "; ".join(evidence)


def duplicate_message(sysid: int, cause: str, url: str) -> str:
    return (
        f"two sources claim system id {sysid} on {url} ({cause}): two vehicles share "
        f"MAV_SYS_ID {sysid}; nothing was sent. Give every vehicle its own MAV_SYS_ID (and "
        "reboot it)"
    )
