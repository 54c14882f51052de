"""One MAVLink link to one ground station over UDP on 127.0.0.1, with radio-like faults.

PX4 runs one MAVLink instance per ground-station link; the sim does the same, so each link has
its own socket, sequence numbers, loss, latency and counters. Loss and latency are applied in
both directions here, so the rest of the sim never has to think about them.
"""

from __future__ import annotations

import contextlib
import os
import random
import re
import socket
import struct
from collections import Counter, deque
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

HOST = "127.0.0.1"
RCVBUF_BYTES = 1 << 20
BATCH_BYTES = 1400  # one tick's stream messages per datagram, under a typical MTU


def _target_offsets() -> dict[int, int]:
    """Message id → byte offset of target_system in the MAVLink 2 payload (wire order)."""
    offsets: dict[int, int] = {}
    for msg_id, cls in mavlink.mavlink_map.items():
        names = list(cls.ordered_fieldnames)
        if "target_system" not in names:
            continue
        tokens = re.findall(r"\d*[a-zA-Z?]", cls.unpacker.format.lstrip("<"))
        if len(tokens) != len(names):
            continue
        before = "".join(tokens[: names.index("target_system")])
        offsets[msg_id] = struct.calcsize("<" + before)
    return offsets


_TARGET_OFFSETS = _target_offsets()


def addressed_elsewhere(buf: bytes, sysid: int) -> bool:
    """Whether this datagram is exactly one MAVLink 2 message for another system id.

    A ground station on udpin sends every message to every vehicle it hears, so in a fleet
    each simulated vehicle would parse the whole fleet's traffic; this header peek lets it skip
    what is not for it without parsing (PX4 drops it too). Anything else is left to the parser.
    """
    if len(buf) < 12 or buf[0] != 0xFD:
        return False
    length = buf[1]
    if len(buf) != 12 + length + (13 if buf[2] & 1 else 0):
        return False
    offset = _TARGET_OFFSETS.get(buf[7] | buf[8] << 8 | buf[9] << 16)
    if offset is None:
        return False
    target = buf[10 + offset] if offset < length else 0  # MAVLink 2 trims trailing zeros
    return target not in (0, sysid)


class _Sink:
    """File-like target for pymavlink's encoder: hands each packed message to the link."""

    def __init__(self, link: GcsLink) -> None:
        self._link = link

    def write(self, buf: bytes) -> None:
        self._link.transmit(bytes(buf))


class GcsLink:
    def __init__(
        self,
        gcs_port: int,
        *,
        sysid: int,
        loss: float = 0.0,
        latency_s: float = 0.0,
        seed: int = 1,
        index: int = 0,
    ) -> None:
        self.gcs_port = gcs_port
        self.dest = (HOST, gcs_port)
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.setblocking(False)
        # A ground station on udpin sends every message to every vehicle it hears (MAVSDK
        # does), so with a fleet each vehicle receives the whole fleet's bursts: room for them.
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        self.mav: Any = mavlink.MAVLink(_Sink(self), srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self._parser: Any = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self._parser.robust_parsing = True
        self.loss = loss
        self.latency_s = latency_s
        self._rng_out = random.Random(seed * 1000 + index * 2)
        self._rng_in = random.Random(seed * 1000 + index * 2 + 1)
        self._out: deque[tuple[float, bytes]] = deque()
        self._in: deque[tuple[float, bytes]] = deque()
        self.cut_until = 0.0
        self.now = 0.0  # wall clock, set by the runner before each batch of work
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.dropped_out = 0
        self.dropped_in = 0
        self._last_name = ""
        self._batch: list[bytes] | None = None

    # -- sending ---------------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        """Encode and transmit one pymavlink message object."""
        self._last_name = msg.get_type()
        self.mav.send(msg)

    def transmit(self, buf: bytes) -> None:
        self.sent[self._last_name] += 1
        if self.now < self.cut_until or (self.loss > 0 and self._rng_out.random() < self.loss):
            self.dropped_out += 1
            return
        if self.latency_s > 0:
            self._out.append((self.now + self.latency_s, buf))
            return
        if self._batch is not None:
            self._batch.append(buf)
            return
        self._sendto(buf)

    def begin_batch(self) -> None:
        """Collect what is sent until end_batch() into as few datagrams as fit (each message
        still meets the loss draw on its own)."""
        self._batch = []

    def end_batch(self) -> None:
        batch, self._batch = self._batch, None
        chunk: list[bytes] = []
        size = 0
        for buf in batch or []:
            if chunk and size + len(buf) > BATCH_BYTES:
                self._sendto(b"".join(chunk))
                chunk, size = [], 0
            chunk.append(buf)
            size += len(buf)
        if chunk:
            self._sendto(b"".join(chunk))

    def _sendto(self, buf: bytes) -> None:
        # Nobody listening yet (ICMP unreachable) or buffer full: drop it, as a radio would.
        with contextlib.suppress(OSError):
            self.sock.sendto(buf, self.dest)

    # -- receiving -------------------------------------------------------------------------
    def read_socket(self) -> list[Any]:
        """Drain the socket; returns messages whose delay has passed."""
        while True:
            try:
                buf, _addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if self.now < self.cut_until or (self.loss > 0 and self._rng_in.random() < self.loss):
                self.dropped_in += 1
                continue
            self._in.append((self.now + self.latency_s, buf))
        return self.due_incoming()

    def due_incoming(self) -> list[Any]:
        msgs: list[Any] = []
        while self._in and self._in[0][0] <= self.now:
            _due, buf = self._in.popleft()
            if addressed_elsewhere(buf, self.sysid):
                continue
            try:
                parsed = self._parser.parse_buffer(buf)
            except Exception:  # a corrupt datagram is dropped, as a radio would
                continue
            for m in parsed or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.received[m.get_type()] += 1
                msgs.append(m)
        return msgs

    def flush_outgoing(self) -> None:
        while self._out and self._out[0][0] <= self.now:
            _due, buf = self._out.popleft()
            if self.now < self.cut_until:
                continue
            self._sendto(buf)

    def next_due(self) -> float | None:
        """Wall time at which a delayed packet must move, or None."""
        dues = [q[0][0] for q in (self._out, self._in) if q]
        return min(dues) if dues else None

    def cut(self, until_wall: float) -> None:
        self.cut_until = until_wall
        self._out.clear()
        self._in.clear()

    def close(self) -> None:
        self.sock.close()
