"""The signed UDP link's data path outside Python (_fastlink.c), once the vehicles are chosen.

Two ways: inline (`enter`: a udpin:// link, MAVSDK's own socket, its recvfrom and sendto
redirected through the rules — no thread of ours) or on a reading thread of its own that hands
MAVSDK's raw:// connection what passes (`start`: udpout://, or where the calls cannot be
redirected).

Why: a relay in Python costs every frame a crossing from MAVSDK's C++ into Python and back (a
thread wake-up, the GIL, two ctypes calls: some 60 µs each way on loopback), which made a
signed parameter round trip 1.5× an unsigned one (docs/signing.md). The native twin applies the
same rules — mavsign.Verifier.filter, sign_frame, the SigningClock's never-repeating timestamp —
on a thread of its own and on MAVSDK's, and tests/test_signing_native.py cross-checks it against
mavsign.py frame by frame. relay.py decides when it may run (a key, UDP, nobody watching frames,
no late listen) and falls back to its own thread where the extension was not built.

Handing over and back is exact: the verifier's streams and clock and the signing clock go in,
and the counts, streams, clocks and system ids come back (`fold`), so a replay of a frame heard
before the handover is still refused, and `status` counts every frame.
"""

from __future__ import annotations

import ctypes
import os
import socket
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

from rtlctl.base import mavsign
from rtlctl.vehicle.signing.clock import SigningClock

if TYPE_CHECKING:
    from rtlctl.vehicle.signing._fastlink import Link


def _load() -> type[Link] | None:
    """Built by `pip install` where a C compiler is at hand (pyproject.toml's ext-modules);
    optional: without it the Python relay does the same, slower."""
    try:
        from rtlctl.vehicle.signing._fastlink import Link
    except ImportError:
        return None
    return Link


NATIVE_LINK = _load()

Address = tuple[str, int]
ENV_OFF = "RTLCTL_SIGNING_NATIVE"  # "0": keep the Python relay (bench/signing.py compares)
ENV_INLINE_OFF = "RTLCTL_SIGNING_INLINE"  # "0": the native path on its own thread, never inline


class MavsdkLib(Protocol):
    """What mavsdk.mavsdk.Mavsdk exposes of its C library (the raw-bytes functions)."""

    _lib: ctypes.CDLL
    _handle: int


def available() -> bool:
    return NATIVE_LINK is not None and os.environ.get(ENV_OFF, "1") != "0"


def inline_available() -> bool:
    """Whether a udpin:// link may be carried inline (MAVSDK's own socket, its calls
    redirected: _fastlink.c's "inline" section); Link.enter says finally whether it can be."""
    return available() and os.environ.get(ENV_INLINE_OFF, "1") != "0"


def _address(function: object) -> int:
    value = ctypes.cast(function, ctypes.c_void_p).value  # type: ignore[arg-type]
    assert value is not None
    return int(value)


def wake_address(sock: socket.socket) -> Address:
    """Where a datagram wakes the socket's reader (its own address; 0.0.0.0 via loopback)."""
    host, port = sock.getsockname()[:2]
    return ("127.0.0.1" if host == "0.0.0.0" else host, port)


class NativePath:
    """One signed UDP link handed to the native Link, and how its state comes back."""

    def __init__(self, sock: socket.socket, key: bytes, clock: SigningClock,
                 verifier: mavsign.Verifier, peers: list[Address], learn_peers: bool) -> None:
        assert NATIVE_LINK is not None
        self._sock = sock
        self._clock = clock
        self._verifier = verifier
        self._base = Counter(verifier.counts)  # what the Python relay counted before
        self._link = NATIVE_LINK(sock.fileno(), key, clock.link_id, clock.next(),
                                    verifier.clock, dict(verifier.streams), list(peers),
                                    learn_peers)
        self.running = False
        self.inline = False

    def enter(self, port: int) -> None:
        """Inline: from now on MAVSDK's own socket bound to `port` verifies what it reads and
        signs what it sends (on MAVSDK's I/O thread: no thread of ours, no hop). Raises
        OSError where MAVSDK's socket calls cannot be redirected."""
        self._link.enter(port)
        self.running = self.inline = True

    def start(self, mavsdk: MavsdkLib) -> None:
        lib = mavsdk._lib
        self._link.start(int(mavsdk._handle), _address(lib.mavsdk_pass_received_raw_bytes),
                         _address(lib.mavsdk_subscribe_raw_bytes_to_be_sent),
                         _address(lib.mavsdk_unsubscribe_raw_bytes_to_be_sent))
        self.running = True

    def stop(self) -> None:
        """MAVSDK sends nothing more through it and its thread has ended: the socket may be
        closed and MAVSDK destroyed (`fold` then brings the last of its state back)."""
        if self.running and self.inline:
            self._link.leave()
        elif self.running:
            self._link.stop(wake_address(self._sock))
        self.running = False

    def fold(self, signed_ids: set[int], unsigned_ids: set[int]) -> None:
        """The native side's counts, streams, clocks and system ids into the relay's own."""
        state = self._link.state()
        counts = self._verifier.counts
        counts.clear()
        counts.update(self._base)
        counts.update({k: v for k, v in state["counts"].items() if v})
        self._verifier.streams.update(state["streams"])
        self._verifier.clock = max(self._verifier.clock, state["clock"])
        self._clock.heard(state["ticks"])  # persisted with the next reservation
        self._clock.keep_reserved()
        signed_ids |= state["signed_ids"]
        unsigned_ids |= state["unsigned_ids"]


def refresher(path: NativePath, signed_ids: set[int],
              unsigned_ids: set[int]) -> Callable[[], None]:
    return lambda: path.fold(signed_ids, unsigned_ids)
