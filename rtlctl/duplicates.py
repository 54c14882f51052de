"""Two sources claiming one system id: told from the vehicle's own clock, before any command.

Two vehicles both set to sysid 1, or one vehicle heard twice through a routing loop, merge into
one "system" in MAVSDK: position and mode flip between them and every command reaches both. A
single autopilot's boot clock (`time_boot_ms` in ATTITUDE and GLOBAL_POSITION_INT, streamed at
10 Hz or more) only moves forward, so a second source shows up within a second as the clock
stepping back or repeating; a doubled HEARTBEAT rate (PX4 sends 1 Hz) is the second witness.
One step back is allowed (a reboot resets the clock); two or more are a verdict. The blind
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


@dataclass
class _Clock:
    last_ms: int | None = None
    samples: int = 0
    regressions: int = 0


@dataclass
class SourceWatch:
    """What one system id sounded like over the settle window."""

    sysid: int
    clocks: dict[str, _Clock] = field(default_factory=dict)
    heartbeat_times_s: list[float] = field(default_factory=list)

    def clock_sample(self, stream: str, time_boot_ms: int) -> None:
        clock = self.clocks.setdefault(stream, _Clock())
        if clock.last_ms is not None and time_boot_ms <= clock.last_ms:
            clock.regressions += 1
        clock.last_ms = time_boot_ms
        clock.samples += 1

    def heartbeat(self, time_s: float) -> None:
        self.heartbeat_times_s.append(time_s)

    def short_heartbeat_gaps(self) -> int:
        times = sorted(self.heartbeat_times_s)
        return sum(1 for a, b in itertools.pairwise(times) if b - a < SHORT_HEARTBEAT_GAP_S)

    def cause(self) -> str | None:
        """None if one source; else the evidence, in words, for the error line."""
        evidence = []
        for stream, clock in sorted(self.clocks.items()):
            if clock.regressions >= MIN_CLOCK_REGRESSIONS:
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
