"""Two sources claiming one system id: told from the vehicle's own clock, before any command.

Two vehicles both set to sysid 1, or one vehicle heard twice through a routing loop, merge into
one "system" in MAVSDK: position and mode flip between them and every command reaches both. A
single autopilot's boot clock (`time_boot_ms` in ATTITUDE and GLOBAL_POSITION_INT, streamed at
10 Hz or more) only moves forward, so a second source shows up within a second as the clock
stepping back or repeating; a doubled HEARTBEAT rate (PX4 sends 1 Hz) is the second witness.
One step back is allowed (a reboot resets the clock); two or more, or one followed by a
clock above where it stepped back from, are a verdict. The blind
spot: two autopilots booted within one message period of each other whose messages also
arrive in that order read as one faster source; then only the heartbeat gaps can tell. MAVLink
sequence numbers would do as well but MAVSDK 4 does not expose them.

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
MIN_STREAM_SAMPLES = 5
MIN_CLOCK_SAMPLES = 8  # over every clock stream


@dataclass
class _Clock:
    last_ms: int | None = None
    high_ms: int | None = None  # the highest clock heard
    back_from_ms: int | None = None  # the highest clock before a step back not yet explained
    samples: int = 0
    regressions: int = 0  # steps back or repeats
    reversals: int = 0  # stepped back, then forward past where it stepped back from
    pending: bool = False  # the last message repeated or stepped back: wait for the next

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

    def clock_sample(self, stream: str, time_boot_ms: int) -> None:
        self.clocks.setdefault(stream, _Clock()).add(time_boot_ms)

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

    def short_heartbeat_gaps(self) -> int:
        times = sorted(self.heartbeat_times_s)
        return sum(1 for a, b in itertools.pairwise(times) if b - a < SHORT_HEARTBEAT_GAP_S)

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
            evidence.append(
                f"{len(self.heartbeat_times_s)} HEARTBEATs came with {gaps} gaps under "
                f"{SHORT_HEARTBEAT_GAP_S:g} s (one autopilot sends 1 Hz)"
            )
        if not evidence:
            return None
        return "; ".join(evidence)


def duplicate_message(sysid: int, cause: str, url: str) -> str:
    return (
        f"two sources claim system id {sysid} on {url} ({cause}): two vehicles share "
        f"MAV_SYS_ID {sysid}, or one vehicle is heard twice through a loop; nothing was sent. "
        "Give every vehicle its own MAV_SYS_ID (and reboot it), or remove the second route"
    )
