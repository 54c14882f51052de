"""The signing relay: MAVSDK talks to a loopback port the relay owns; the relay owns the link.

MAVSDK 4.1 cannot sign, so every UDP connection goes through this relay (vehicle/fleet.py
inserts it; MAVSDK gets `udpout://127.0.0.1:PORT`). With a key, each frame MAVSDK sends is
signed on its way out (this connection's link id, a clock that never goes back) and each frame
from the link must verify — unsigned, wrongly signed and replayed ones are dropped and counted;
the rest reach MAVSDK with the signature taken off. Without a key the relay only passes bytes
through and notes who signs, so a signing vehicle is named before anything is written to it;
on a udpin:// link where nothing signed (and no copy) was heard it then steps aside
(can_step_aside; vehicle/fleet.py hands the port to MAVSDK), because every datagram through the
relay costs two more system calls and an event-loop wake-up in rtlctl's process, which a user
who does not sign should not pay. While it relays it notes each frame's sequence number
(base/seqsources.py): a frame heard twice (same number, same payload: one vehicle over two
routes) reaches MAVSDK once, and discovery learns whether one system id has two independent
senders.

Cheap on purpose: two non-blocking UDP sockets read by the command's own event loop
(`add_reader`; one datagram per wake-up, every waiting one in a burst), frames handled as bytes
(no decoding), one SHA-256 per frame verified in one loop per datagram (Verifier.filter), one
hash and a few dict operations per frame for the sequence numbers, no thread and nothing per
vehicle — a fleet is just more frames.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from rtlctl.base import mavsign
from rtlctl.base.seqsources import SeqEvidence
from rtlctl.base.signingkey import SigningKey
from rtlctl.vehicle import prebind
from rtlctl.vehicle.signing.clock import SigningClock
from rtlctl.vehicle.signing.serialport import StreamFramer, open_serial, parse_serial

Address = tuple[str, int]
RCVBUF_BYTES = 4 << 20  # a fleet's parameter burst, while the loop is busy elsewhere
MAX_EARLY = 512  # datagrams kept until MAVSDK's first one says where it listens
# ... of which only the last moment's are handed over: a backlog delivered at once would look
# like two vehicles sending one system id's HEARTBEATs (base/duplicates.py).
EARLY_KEEP_S = 0.25
MAX_DRAIN = 256  # datagrams read per wake-up before the loop gets to run anything else
# A wake-up this soon after the last one is a burst: drain it. Otherwise read the one datagram
# that woke us and return — the read that would find the socket empty is a system call per
# datagram (the dearest part of a hop on a virtual machine), and epoll wakes us again at once
# if a second one was waiting.
BURST_GAP_S = 0.002
COALESCE_BYTES = 1200  # a datagram to MAVSDK: under any MTU, as PX4's batched UDP sends
RELAYED_SCHEMES = ("udpin", "udpout", "serial", "serial_flowcontrol")
_STX = (bytes([mavsign.STX_V2]), bytes([mavsign.STX_V1]))


@dataclass
class LinkStats:
    """What the relay saw on the link: verdict counts (mavsign.Verifier), and who signs."""

    counts: Counter[str] = field(default_factory=Counter)
    signed_sysids: set[int] = field(default_factory=set)
    unsigned_sysids: set[int] = field(default_factory=set)
    signing: bool = False  # a key verifies what passes

    def dropped(self) -> int:
        return sum(v for k, v in self.counts.items() if k not in mavsign.PASSING)

    def as_dict(self) -> dict[str, object]:
        return {
            "signing": self.signing,
            "accepted": self.counts["accepted"],
            "dropped_unsigned": self.counts["unsigned"],
            "dropped_bad_signature": self.counts["bad_signature"],
            "dropped_replayed": self.counts["replayed"],
        }


def relayed(url: str) -> bool:
    return url.split("://", 1)[0] in RELAYED_SCHEMES


def _host_port(url: str) -> Address:
    host, _sep, port = url.split("://", 1)[1].rpartition(":")
    return host, int(port)


def _udp_socket(bind: Address) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        sock.bind(bind)
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


def _send(sock: socket.socket, data: bytes, addr: Address) -> None:
    # A full buffer or an ICMP error from a peer not listening yet: dropped, as a radio would.
    with contextlib.suppress(OSError):
        sock.sendto(data, addr)


class SigningRelay:
    """One link, one optional key, every vehicle on it."""

    def __init__(self, key: SigningKey | None, clock: SigningClock | None = None) -> None:
        self._key = key.secret if key is not None else None
        self.clock = clock if key is None or clock is not None else SigningClock()
        # A new stream more than a minute older than now is a capture from another session.
        self.verifier = (mavsign.Verifier(self._key, clock=mavsign.now_ticks())
                         if self._key is not None else None)
        self.stats = LinkStats(signing=key is not None)
        if self.verifier is not None:
            self.stats.counts = self.verifier.counts
        self.observers: list[Callable[[bytes, str], None]] = []
        # Who sends on the link, by MAVLink sequence numbers (base/seqsources.py): discovery
        # asks it whether a system id has two senders; exact copies are dropped here.
        self.sequences = SeqEvidence()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._link: socket.socket | None = None
        self._local: socket.socket | None = None
        self._fixed_peer: Address | None = None  # udpout: the one address we send to
        self._peers: dict[Address, None] = {}  # udpin: everyone heard (ordered set)
        self._mavsdk: Address | None = None
        self._early: list[tuple[float, bytes]] = []  # (when, datagram) before MAVSDK spoke
        self._serial: int | None = None  # a serial link's file descriptor
        self._framer = StreamFramer()
        self._link_woke_s = 0.0  # monotonic time of the last wake-up, per direction
        self._mavsdk_woke_s = 0.0
        # When the link was opened (vehicle/prebind.py: maybe as the process started): from
        # then on the kernel keeps what arrives, so discovery's listen counts from here ...
        self.opened_s = 0.0
        # ... and, per autopilot, from the first drain that brought its frames (the kernel
        # kept them for at most that long).
        self.first_heard_s: dict[int, float] = {}
        self._sources_seen = 0

    # -- opening ------------------------------------------------------------------------------
    async def open(self, url: str) -> str:
        """Bind the link as `url` says; return the loopback URL MAVSDK is to connect to.
        Raises OSError when the link cannot be opened (the caller names it)."""
        self._loop = asyncio.get_running_loop()
        scheme = url.split("://", 1)[0]
        self.opened_s = time.monotonic()
        if scheme.startswith("serial"):
            return self._open_serial(url)
        host, port = _host_port(url)
        if scheme == "udpin":
            adopted = prebind.adopt(host, port)  # bound as the process started
            prebind.release()  # a guess for another URL must not hold this port
            if adopted is not None:
                self._link, self.opened_s = adopted
            else:
                self._link = _udp_socket((host, port))
        else:
            self._fixed_peer = (socket.gethostbyname(host), port)
            local = self._fixed_peer[0].startswith("127.")
            self._link = _udp_socket(("127.0.0.1" if local else "0.0.0.0", 0))
        self._local = _udp_socket(("127.0.0.1", 0))
        self._loop.add_reader(self._link.fileno(), self._drain_link)
        self._loop.add_reader(self._local.fileno(), self._drain_mavsdk)
        return f"udpout://127.0.0.1:{self._local.getsockname()[1]}"

    def _open_serial(self, url: str) -> str:
        assert self._loop is not None
        self._serial = open_serial(*parse_serial(url))
        self._local = _udp_socket(("127.0.0.1", 0))
        self._loop.add_reader(self._serial, self._drain_serial)
        self._loop.add_reader(self._local.fileno(), self._drain_mavsdk)
        return f"udpout://127.0.0.1:{self._local.getsockname()[1]}"

    def _drain_serial(self) -> None:
        """What the serial port has, cut into frames (and verified, with a key), passed on in
        datagrams of whole frames."""
        assert self._serial is not None and self._loop is not None
        try:
            data = os.read(self._serial, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:  # unplugged: stop reading (MAVSDK then reports the vehicle lost)
            self._loop.remove_reader(self._serial)
            return
        frames = self._framer.feed(data)
        if self.verifier is None:
            frames = [f for f in frames if self._note(f)]  # a copy comes back empty
        else:
            frames = [f for f in (self._verify(frame) for frame in frames) if f]
        chunk: list[bytes] = []  # whole frames only, in datagrams MAVSDK reads in one piece
        size = 0
        for frame in frames:
            if chunk and size + len(frame) > COALESCE_BYTES:
                self._to_mavsdk(b"".join(chunk))
                chunk, size = [], 0
            chunk.append(frame)
            size += len(frame)
        if chunk:
            self._to_mavsdk(b"".join(chunk))
        if len(self.sequences.sources) != self._sources_seen:
            self._stamp_new_senders(time.monotonic())

    def _drain_link(self, burst: bool = False) -> int:
        """Every datagram waiting (bounded) per wake-up — asyncio's datagram transport reads
        one per loop iteration — passed on to MAVSDK in datagrams of up to COALESCE_BYTES, as
        PX4 packs its own: a burst costs MAVSDK one receive, not one per message. Returns how
        many it read (`burst`: up to MAX_DRAIN, whenever it was woken)."""
        assert self._link is not None
        pending: list[bytes] = []
        size = 0
        now_s = time.monotonic()
        burst = burst or now_s - self._link_woke_s < BURST_GAP_S
        self._link_woke_s = now_s
        read = 0
        for _ in range(MAX_DRAIN if burst else 1):
            try:
                data, addr = self._link.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                read += 1
                continue  # an ICMP error queued on the socket: the next datagram is real
            read += 1
            if self._fixed_peer is None and addr not in self._peers and data[:1] in _STX:
                self._peers[addr] = None  # as MAVSDK: answer everyone who speaks MAVLink
            out = self._verify(data) if self.verifier is not None else self._note(data)
            if not out:
                continue
            if pending and size + len(out) > COALESCE_BYTES:
                self._to_mavsdk(b"".join(pending))
                pending, size = [], 0
            pending.append(out)
            size += len(out)
        if pending:
            self._to_mavsdk(b"".join(pending))
        if len(self.sequences.sources) != self._sources_seen:
            self._stamp_new_senders(now_s)
        return read

    def _stamp_new_senders(self, now_s: float) -> None:
        self._sources_seen = len(self.sequences.sources)
        for sysid in self.autopilot_sysids():
            self.first_heard_s.setdefault(sysid, now_s)

    def drain_now(self) -> None:
        """Read everything the link has waiting, now: what arrived until this moment is then
        counted (`autopilot_sysids`) and on its way to MAVSDK."""
        if self._serial is not None:
            self._drain_serial()
        else:
            while self._link is not None and self._drain_link(burst=True) == MAX_DRAIN:
                pass

    def autopilot_sysids(self) -> set[int]:
        """Every system id heard from an autopilot component (id 1, as MAVSDK counts one) on
        the link — passed on to MAVSDK, so discovery must come to list them all."""
        return {sysid for (sysid, compid) in self.sequences.sources if compid == 1 and sysid}

    def _drain_mavsdk(self) -> None:
        assert self._local is not None
        now_s = time.monotonic()
        reads = MAX_DRAIN if now_s - self._mavsdk_woke_s < BURST_GAP_S else 1
        self._mavsdk_woke_s = now_s
        for _ in range(reads):
            try:
                data, addr = self._local.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            if data:
                self._from_mavsdk(data, addr)

    def _to_mavsdk(self, out: bytes) -> None:
        if self._mavsdk is not None and self._local is not None:
            _send(self._local, out, self._mavsdk)
        elif len(self._early) < MAX_EARLY:
            self._early.append((time.monotonic(), out))

    def close(self) -> None:
        if self._serial is not None:
            if self._loop is not None:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(self._serial)
            with contextlib.suppress(OSError):
                os.close(self._serial)
            self._serial = None
        for sock in (self._link, self._local):
            if sock is None:
                continue
            if self._loop is not None:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(sock.fileno())
            sock.close()
        self._link = self._local = None

    # -- vehicle → MAVSDK ---------------------------------------------------------------------
    def _note(self, data: bytes) -> bytes:
        """No key: pass the datagram through (copies of a frame just heard left out), noting who
        signs from each frame's incompat-flags byte (a router may pack several vehicles' frames
        in one datagram, and the step-aside — can_step_aside — must not miss a signing one)."""
        i, n = 0, len(data)
        signed, unsigned = self.stats.signed_sysids, self.stats.unsigned_sysids
        while i + mavsign.HEADER_V2 <= n and data[i] == mavsign.STX_V2:
            if data[i + 2] & mavsign.IFLAG_SIGNED:
                signed.add(data[i + 5])
                i += mavsign.HEADER_V2 + 2 + mavsign.SIGNATURE_LEN + data[i + 1]
            else:
                unsigned.add(data[i + 5])
                i += mavsign.HEADER_V2 + 2 + data[i + 1]
        heard = self.sequences.heard_frame
        kept: list[bytes] | None = None  # built only once a copy is to be left out
        for start, end in mavsign.frames(data):
            frame = data[start:end]
            if self.observers:
                verdict = "signed" if mavsign.is_signed(frame) else "unsigned"
                for observer in self.observers:
                    observer(frame, verdict)
            if heard(frame):
                if kept is not None:
                    kept.append(frame)
            elif kept is None:
                kept = [data[:start]]  # a copy: the frames before it go on, it does not
        return data if kept is None else b"".join(kept)

    def _verify(self, data: bytes) -> bytes:
        """What of a datagram from the link passes the key (signatures taken off)."""
        assert self.verifier is not None
        if not self.observers:  # every datagram MAVSDK is to get: one tight loop
            # A copy was refused as replayed already: the sequence numbers only learn senders.
            return self.verifier.filter(data, self.stats.signed_sysids,
                                        self.stats.unsigned_sysids, self.sequences.heard_frame)
        verdict_of = self.verifier.verdict
        out = []
        for start, end in mavsign.frames(data):
            frame = data[start:end]
            verdict = verdict_of(frame)
            for observer in self.observers:
                observer(frame, verdict)
            if verdict == "accepted":
                self.stats.signed_sysids.add(frame[5])
                self.sequences.heard_frame(frame)
                out.append(mavsign.strip_signature(frame))
            elif verdict == "radio":
                out.append(frame)
            elif verdict == "unsigned":
                self.stats.unsigned_sysids.add(mavsign.source(frame)[0])
        return b"".join(out)

    # -- MAVSDK → vehicle ---------------------------------------------------------------------
    def _from_mavsdk(self, data: bytes, addr: Address) -> None:
        """MAVSDK's frames to the link. The first sender on the loopback port is MAVSDK (it
        connects at once); anyone else on this machine is not signed for."""
        if self._mavsdk is None:
            self._mavsdk = addr
            self._flush_early()
        elif addr != self._mavsdk:
            self.stats.counts["foreign_local"] += 1
            return
        self.send(data)

    def _flush_early(self) -> None:
        from rtlctl.vehicle.sockbuf import enlarge_receive_buffer

        assert self._mavsdk is not None
        enlarge_receive_buffer(f"udpin://127.0.0.1:{self._mavsdk[1]}")  # MAVSDK's own socket
        early, self._early = self._early, []
        fresh_from = time.monotonic() - EARLY_KEEP_S
        if self._local is not None:
            for when, out in early:
                if when >= fresh_from:
                    _send(self._local, out, self._mavsdk)

    def send(self, data: bytes, *, sign: bool = True) -> None:
        """Frames to the link: signed when there is a key (and `sign`), as they are otherwise."""
        if self._link is None and self._serial is None:
            return
        if self._key is not None and sign:
            data = self._sign(data)
            if not data:
                return
        if self._serial is not None:
            with contextlib.suppress(OSError):  # a full output buffer drops, as a radio
                os.write(self._serial, data)
            return
        assert self._link is not None
        if self._fixed_peer is not None:
            _send(self._link, data, self._fixed_peer)
            return
        for peer in self._peers:
            _send(self._link, data, peer)

    def _sign(self, data: bytes) -> bytes:
        assert self._key is not None and self.clock is not None
        clock = self.clock
        if self.verifier is not None:
            clock.heard(self.verifier.clock)  # never behind what the vehicle sent
        if (data[0] == mavsign.STX_V2 and len(data) == mavsign.HEADER_V2 + 2 + data[1]
                and not data[2] & mavsign.IFLAG_SIGNED):
            # MAVSDK sends one unsigned frame a datagram: signed as it is, no splitting.
            return mavsign.sign_frame(data, self._key, clock.link_id, clock.next())
        out = []
        for start, end in mavsign.frames(data):
            frame = data[start:end]
            if frame[0] != mavsign.STX_V2:
                continue  # MAVLink 1 cannot carry a signature; a signing vehicle ignores it
            if mavsign.is_signed(frame):
                frame = mavsign.strip_signature(frame)
            out.append(mavsign.sign_frame(frame, self._key, clock.link_id, clock.next()))
        return b"".join(out)

    # -- without a key, once the vehicles are chosen ------------------------------------------
    def can_step_aside(self) -> bool:
        """No key, a udpin:// link, nothing signed heard and nobody watching frames: the relay
        has nothing left to do, and MAVSDK may take the link itself (vehicle/fleet.py), so that
        a link without a key costs what a direct one does. udpout:// and serial keep the relay:
        a vehicle answering a udpout sender follows its source port, and a serial port is
        opened once."""
        return (self._key is None and self._link is not None and self._fixed_peer is None
                and not self.stats.signed_sysids and not self.observers
                and not self.sequences.copies)  # copies: MAVSDK would get each frame twice

    # -- for `rtlctl signing` -----------------------------------------------------------------
    def use_key(self, key: SigningKey) -> None:
        """Start signing and verifying with `key` on this open link (after SETUP_SIGNING)."""
        self._key = key.secret
        if self.clock is None:
            self.clock = SigningClock()
        self.verifier = mavsign.Verifier(self._key, clock=self.clock.next())
        self.stats.counts = self.verifier.counts
        self.stats.signing = True

    @property
    def is_open(self) -> bool:
        """The relay still owns the link (False once closed, or stepped aside for MAVSDK)."""
        return self._link is not None or self._serial is not None

    @property
    def has_peer(self) -> bool:
        return self._serial is not None or self._fixed_peer is not None or bool(self._peers)
