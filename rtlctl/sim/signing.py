"""The sim's MAVLink signing, as ArduPilot does it once a key is set.

With a key, every message the sim sends is signed, and every message it receives must be signed
with the key and newer than the last of its stream; anything else is ignored (logged and counted
as rejected), except unsigned RADIO_STATUS, which radios inject. SETUP_SIGNING sets the key (the
all-zero key turns signing off). One state per vehicle, shared by its links. The signing itself
is rtlctl.base.mavsign, the relay's, cross-checked against pymavlink's in tests.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from rtlctl.base import mavsign

SIM_LINK_ID = 0


def message_name(msg_id: int) -> str:
    cls = mavlink.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else f"#{msg_id}"


class SimSigning:
    def __init__(self, key: bytes | None, log: Callable[[str], None]) -> None:
        self._log = log
        self.rejected: Counter[str] = Counter()
        self._key: bytes | None = None
        self._ticks = 0
        self.verifier: mavsign.Verifier | None = None
        self.set_key(key, 0)

    @property
    def active(self) -> bool:
        return self._key is not None

    def set_key(self, key: bytes | None, initial_ticks: int) -> None:
        """SETUP_SIGNING: a key (never logged), or None / all zeros to sign no more."""
        if key is None or not any(key):
            self._key, self.verifier = None, None
            return
        self._key = bytes(key)
        self._ticks = max(self._ticks, initial_ticks, mavsign.now_ticks())
        self.verifier = mavsign.Verifier(self._key, clock=self._ticks)

    def outgoing(self, buf: bytes) -> bytes:
        """A packed frame as it goes on the wire."""
        if self._key is None or buf[0] != mavsign.STX_V2:
            return buf
        self._ticks = max(self._ticks + 1, mavsign.now_ticks())
        return mavsign.sign_frame(buf, self._key, SIM_LINK_ID, self._ticks)

    def incoming(self, buf: bytes) -> bytes:
        """The frames of a datagram that the vehicle accepts (all of them without a key)."""
        verifier = self.verifier
        if verifier is None:
            return buf
        kept = bytearray()
        for start, end in mavsign.frames(buf):
            frame = buf[start:end]
            verdict = verifier.verdict(frame)
            if verdict in mavsign.PASSING:
                kept += frame
                continue
            self.rejected[verdict] += 1
            sysid, compid, msg_id = mavsign.source(frame)
            self._log(
                f"signing rejected {message_name(msg_id)} from {sysid}/{compid} ({verdict}; "
                f"{sum(self.rejected.values())} rejected)"
            )
        self._ticks = max(self._ticks, verifier.clock)
        return bytes(kept)
