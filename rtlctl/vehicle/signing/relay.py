"""The signing relay: it owns the link, and MAVSDK gets the link's bytes in process.

MAVSDK 4.1 cannot sign, so every UDP and serial connection goes through this relay
(vehicle/fleet.py inserts it). MAVSDK opens a `raw://` connection and the relay is its link
(`attach`): what the link brings is handed to MAVSDK's parser with one call
(pass_received_raw_bytes), and what MAVSDK sends comes here as a callback on MAVSDK's own
thread (subscribe_raw_bytes_to_be_sent), signed and sent on that thread. There is no loopback
port: no second hop per datagram, and nobody else on the computer can talk to MAVSDK past the
relay.

With a key, each frame MAVSDK sends is signed on its way out (this connection's link id, a
clock that never goes back) and each frame from the link must verify — unsigned, wrongly
signed and replayed ones are dropped and counted; the rest reach MAVSDK with the signature
taken off; on a udpin:// link, once the vehicles are chosen, MAVSDK takes the port and the
same rules run inline in its own socket calls (go_inline; vehicle/signing/native.py). Without a
key the relay only passes bytes through and notes who signs, so a signing
vehicle is named before anything is written to it; on a udpin:// link where nothing signed
(and no copy) was heard it then steps aside (can_step_aside; vehicle/fleet.py hands the port to
MAVSDK), because every datagram through the relay costs a read in Python and a call into
MAVSDK, which a user who does not sign should not pay. While it relays it notes each frame's
sequence number (base/seqsources.py): a frame heard twice (same number, same payload: one
vehicle over two routes) reaches MAVSDK once, and discovery learns whether one system id has
two independent senders.

Cheap on purpose: while the vehicles are being found, the link is read by the command's own
event loop (`add_reader`; discovery's drain_now needs it there); once they are chosen, a signed
UDP link is handed to the native path (vehicle/signing/native.py: no frame enters Python), and
any other UDP link is read by a thread of the relay's own (run_on_thread: a blocking receive,
the GIL released while it waits, no event-loop wake-up per datagram). Frames are handled as
bytes (no decoding): one SHA-256 per frame verified in one loop per datagram
(Verifier.filter), one hash and a few dict operations per frame for the sequence numbers,
nothing per vehicle — a fleet is just more frames.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from rtlctl.base import mavsign
from rtlctl.base.seqsources import SeqEvidence
from rtlctl.base.signingkey import SigningKey
from rtlctl.vehicle import prebind
from rtlctl.vehicle.signing import native
from rtlctl.vehicle.signing.clock import SigningClock
from rtlctl.vehicle.signing.serialport import StreamFramer, open_serial, parse_serial

Address = tuple[str, int]
RCVBUF_BYTES = 4 << 20  # a fleet's parameter burst, while the loop is busy elsewhere
MAX_EARLY = 512  # datagrams kept until MAVSDK's first one says where it listens
# ... of which only the last moment's are handed over: a backlog delivered at once would look
# like two vehicles sending one system id's HEARTBEATs (base/duplicates.py).
EARLY_KEEP_S = 0.25
THREAD_STOP_S = 2.0  # the reading thread takes microseconds to stop; never hang a command on it
FOLD_S = 5.0  # the native path's counts and timestamps back into Python (persisted) this often
MAX_DRAIN = 256  # datagrams read per wake-up before the loop gets to run anything else
# A wake-up this soon after the last one is a burst: drain it. Otherwise read the one datagram
# that woke us and return — the read that would find the socket empty is a system call per
# datagram (the dearest part of a hop on a virtual machine), and epoll wakes us again at once
# if a second one was waiting.
BURST_GAP_S = 0.002
COALESCE_BYTES = 1200  # frames handed to MAVSDK in one call (a serial link's, a burst's)
RELAYED_SCHEMES = ("udpin", "udpout", "serial", "serial_flowcontrol")
RAW_URL = "raw://"  # MAVSDK's connection to the relay (`attach`)
_STX = (bytes([mavsign.STX_V2]), bytes([mavsign.STX_V1]))


class RawLink(Protocol):
    """MAVSDK's side of a `raw://` connection (mavsdk.mavsdk.Mavsdk has these three)."""

    def pass_received_raw_bytes(self, data: bytes) -> None: ...

    def subscribe_raw_bytes_to_be_sent(self, callback: Callable[[bytes], None]) -> object: ...

    def unsubscribe_raw_bytes_to_be_sent(self, handle: object) -> None: ...


@dataclass
class LinkStats:
    """What the relay saw on the link: verdict counts (mavsign.Verifier), and who signs."""

    counts: Counter[str] = field(default_factory=Counter)
    signed_sysids: set[int] = field(default_factory=set)
    unsigned_sysids: set[int] = field(default_factory=set)
    signing: bool = False  # a key verifies what passes
    # While the native path runs (vehicle/signing/native.py) the counts live there: this
    # brings them here first.
    refresh: Callable[[], None] | None = None
    # What carries the signed link (status shows it): "python" (the relay's own thread or the
    # loop), "native" (native.py's reading thread) or "inline" (MAVSDK's socket calls)
    carrier: str = "python"

    def dropped(self) -> int:
        if self.refresh is not None:
            self.refresh()
        counts = dict(self.counts)  # one copy: the relay's thread may add a verdict meanwhile
        return sum(v for k, v in counts.items() if k not in mavsign.PASSING)

    def as_dict(self) -> dict[str, object]:
        if self.refresh is not None:
            self.refresh()
        out: dict[str, object] = {
            "signing": self.signing,
            "accepted": self.counts["accepted"],
            "dropped_unsigned": self.counts["unsigned"],
            "dropped_bad_signature": self.counts["bad_signature"],
            "dropped_replayed": self.counts["replayed"],
        }
        if self.signing:  # what carries the signed link (docs/signing.md)
            out["relay"] = self.carrier
        return out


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
        sock.sendto(data, socket.MSG_DONTWAIT, addr)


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
        self._mavsdk: RawLink | None = None
        self._raw_handle: object = None
        # send() runs on MAVSDK's threads (its raw callback) and on the loop (`rtlctl signing`):
        # one signer at a time, so the clock never repeats a timestamp.
        self._sending = threading.Lock()
        self._thread: threading.Thread | None = None  # run_on_thread
        self._native: native.NativePath | None = None  # run_on_thread, with a key
        self._fold_timer: asyncio.TimerHandle | None = None
        self._stopping = False
        self._detached = False  # MAVSDK has gone: nothing is kept for it any more
        self._fixed_peer: Address | None = None  # udpout: the one address we send to
        self._peers: dict[Address, None] = {}  # udpin: everyone heard (ordered set)
        self._peer_list: tuple[Address, ...] = ()  # the same, for MAVSDK's thread to iterate
        self._early: list[tuple[float, bytes]] = []  # (when, datagram) before MAVSDK spoke
        self._serial: int | None = None  # a serial link's file descriptor
        self._framer = StreamFramer()
        self._link_woke_s = 0.0  # monotonic time of the last wake-up
        # When the link was opened (vehicle/prebind.py: maybe as the process started): from
        # then on the kernel keeps what arrives, so discovery's listen counts from here ...
        self.opened_s = 0.0
        # ... and, per autopilot, from the first drain that brought its frames (the kernel
        # kept them for at most that long).
        self.first_heard_s: dict[int, float] = {}
        self._sources_seen = 0

    # -- opening ------------------------------------------------------------------------------
    async def open(self, url: str) -> str:
        """Bind the link as `url` says; return the URL MAVSDK is to connect to (`raw://`, then
        `attach`). Until MAVSDK is attached the relay keeps what arrives (MAX_EARLY).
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
        self._loop.add_reader(self._link.fileno(), self._drain_link)
        return RAW_URL

    def _open_serial(self, url: str) -> str:
        assert self._loop is not None
        self._serial = open_serial(*parse_serial(url))
        self._loop.add_reader(self._serial, self._drain_serial)
        return RAW_URL

    def attach(self, mavsdk: RawLink) -> None:
        """MAVSDK's `raw://` connection is open: from now on it gets the link's frames, and
        what it sends comes here (on MAVSDK's thread). What arrived in the last EARLY_KEEP_S
        goes first: an older backlog at once would look like two vehicles sending one system
        id's HEARTBEATs (base/duplicates.py)."""
        self._mavsdk = mavsdk
        self._raw_handle = mavsdk.subscribe_raw_bytes_to_be_sent(self.send)
        early, self._early = self._early, []
        fresh_from = time.monotonic() - EARLY_KEEP_S
        for when, out in early:
            if when >= fresh_from:
                mavsdk.pass_received_raw_bytes(out)

    def run_on_thread(self, *, allow_native: bool = True) -> None:
        """The vehicles are chosen: from now on the UDP link is read off the event loop. The
        command's loop is then not woken per datagram (its wake-up and callback cost more than
        the relay's own work), and a dashboard being drawn no longer holds back what the vehicle
        sends. With a key and nobody watching frames, the native path takes the link over
        (vehicle/signing/native.py: no frame enters Python); otherwise, or where it was not
        built, a thread of the relay's own reads it. `allow_native=False` while a late listen
        still needs the sequence numbers (vehicle/fleet.py). Discovery reads on the loop
        (drain_now), and a serial link stays there (a radio's few hundred frames a second)."""
        if self._link is None or self._mavsdk is None or self._thread is not None:
            return
        if self._native is not None:
            return
        assert self._loop is not None
        self._loop.remove_reader(self._link.fileno())
        self._link.setblocking(True)  # its sends do not wait (MSG_DONTWAIT)
        if allow_native and self._start_native():
            return
        self._stopping = False
        self._thread = threading.Thread(target=self._read_link, args=(self._link,),
                                        name="rtlctl-signing-relay", daemon=True)
        self._thread.start()

    def _start_native(self) -> bool:
        mavsdk = self._mavsdk
        if (not native.available() or self._key is None or self.verifier is None
                or self.clock is None or self.observers or self._link is None
                or not hasattr(mavsdk, "_lib")):
            return False
        peers = [self._fixed_peer] if self._fixed_peer is not None else list(self._peer_list)
        with self._sending:  # from here send() passes nothing: MAVSDK's frames go natively
            path = native.NativePath(self._link, self._key, self.clock, self.verifier, peers,
                                     learn_peers=self._fixed_peer is None)
            self._native = path
        assert mavsdk is not None
        # Python's callback off before the native one is on: a frame in between is lost (and
        # retried by MAVSDK), never sent twice under two timestamps.
        with contextlib.suppress(Exception):
            mavsdk.unsubscribe_raw_bytes_to_be_sent(self._raw_handle)
        try:
            path.start(mavsdk)  # type: ignore[arg-type]  # a real MAVSDK: _lib, _handle
        except OSError:  # no thread to be had: the Python relay goes on as before
            self._native = None
            self._raw_handle = mavsdk.subscribe_raw_bytes_to_be_sent(self.send)
            return False
        self.stats.refresh = native.refresher(path, self.stats.signed_sysids,
                                              self.stats.unsigned_sysids)
        self.stats.carrier = "native"
        self._fold_periodically()
        return True

    def can_go_inline(self) -> bool:
        """A key, a udpin:// link, nobody watching frames and no copies heard: MAVSDK may take
        the port itself with the rules inline in its socket calls (native.py), so that a
        signed frame crosses no thread an unsigned one does not."""
        return (self._key is not None and self.verifier is not None and self.clock is not None
                and native.inline_available() and self._link is not None
                and self._fixed_peer is None and not self.observers
                and not self.sequences.copies and self._mavsdk is not None
                and self._native is None and self._thread is None)

    def go_inline(self) -> bool:
        """The port becomes MAVSDK's (vehicle/fleet.py opens udpin:// on it next) with the
        rules inline: the verifier's streams and both clocks handed over as to the native
        path, the Python signer silenced, the relay's socket closed. False, and nothing
        changed, where MAVSDK's socket calls cannot be redirected."""
        if not self.can_go_inline():
            return False
        sock, mavsdk, loop = self._link, self._mavsdk, self._loop
        assert sock is not None and mavsdk is not None and loop is not None
        assert self._key is not None and self.clock is not None and self.verifier is not None
        with self._sending:  # from here send() passes nothing: MAVSDK's frames are signed inline
            path = native.NativePath(sock, self._key, self.clock, self.verifier, [],
                                     learn_peers=False)
            try:
                path.enter(sock.getsockname()[1])
            except OSError:
                return False
            self._native = path
        with contextlib.suppress(Exception):
            mavsdk.unsubscribe_raw_bytes_to_be_sent(self._raw_handle)
        with contextlib.suppress(Exception):
            loop.remove_reader(sock.fileno())
        with self._sending:
            sock.close()
            self._link = None
        self.stats.refresh = native.refresher(path, self.stats.signed_sysids,
                                              self.stats.unsigned_sysids)
        self.stats.carrier = "inline"
        self._fold_periodically()
        return True

    def _fold_periodically(self) -> None:
        """The native path's timestamps persisted (SigningClock's reservation) as they go."""
        if self._native is None or self._loop is None:
            return
        if self.stats.refresh is not None:
            self.stats.refresh()
        self._fold_timer = self._loop.call_later(FOLD_S, self._fold_periodically)

    def _stop_native(self) -> None:
        path, self._native = self._native, None
        if self._fold_timer is not None:
            self._fold_timer.cancel()
            self._fold_timer = None
        if path is None:
            return
        path.stop()
        path.fold(self.stats.signed_sysids, self.stats.unsigned_sysids)
        self.stats.refresh = None
        if self._link is not None:
            self._link.setblocking(False)

    def _read_link(self, sock: socket.socket) -> None:
        recv = sock.recvfrom
        while True:
            try:
                data, addr = recv(65535)
            except ConnectionError:
                continue  # an ICMP error queued on the socket: the next datagram is real
            except OSError:
                return
            if self._stopping:
                return
            out = self._take(data, addr)
            if out:
                self._to_mavsdk(out)
                if len(self.sequences.sources) != self._sources_seen:
                    self._stamp_new_senders(time.monotonic())

    def _stop_thread(self) -> None:
        """Wake the reading thread (an empty datagram to its own socket) and wait for it: its
        socket must not be closed under it, nor MAVSDK destroyed while it passes frames on."""
        thread, self._thread = self._thread, None
        if thread is None or self._link is None:
            return
        self._stopping = True
        with contextlib.suppress(OSError):
            self._link.sendto(b"", socket.MSG_DONTWAIT, native.wake_address(self._link))
        thread.join(THREAD_STOP_S)
        self._link.setblocking(False)  # drain_now reads it without waiting again

    def detach(self) -> None:
        """MAVSDK is about to go: nothing more is handed to it, nor sent for it."""
        self._stop_native()
        self._stop_thread()
        mavsdk, self._mavsdk = self._mavsdk, None
        if mavsdk is not None:
            with contextlib.suppress(Exception):
                mavsdk.unsubscribe_raw_bytes_to_be_sent(self._raw_handle)
        self._detached = True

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
            out = self._take(data, addr)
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

    def _take(self, data: bytes, addr: Address) -> bytes:
        """One datagram from the link: its sender noted, what of it MAVSDK is to get returned."""
        if self._fixed_peer is None and addr not in self._peers and data[:1] in _STX:
            self._peers[addr] = None  # as MAVSDK: answer everyone who speaks MAVLink
            self._peer_list = tuple(self._peers)
        return self._verify(data) if self.verifier is not None else self._note(data)

    def _stamp_new_senders(self, now_s: float) -> None:
        self._sources_seen = len(self.sequences.sources)
        for sysid in self.autopilot_sysids():
            self.first_heard_s.setdefault(sysid, now_s)

    def drain_now(self) -> None:
        """Read everything the link has waiting, now: what arrived until this moment is then
        counted (`autopilot_sysids`) and on its way to MAVSDK."""
        if self._serial is not None:
            self._drain_serial()
        elif self._thread is not None or self._native is not None:
            return  # read as it comes, off the loop
        else:
            while self._link is not None and self._drain_link(burst=True) == MAX_DRAIN:
                pass

    def autopilot_sysids(self) -> set[int]:
        """Every system id heard from an autopilot component (id 1, as MAVSDK counts one) on
        the link — passed on to MAVSDK, so discovery must come to list them all."""
        return {sysid for (sysid, compid) in list(self.sequences.sources)  # one atomic copy
                if compid == 1 and sysid}

    def _to_mavsdk(self, out: bytes) -> None:
        mavsdk = self._mavsdk
        if mavsdk is not None:
            mavsdk.pass_received_raw_bytes(out)
        elif not self._detached and len(self._early) < MAX_EARLY:
            self._early.append((time.monotonic(), out))

    def close(self) -> None:
        self.detach()
        if self._serial is not None:
            if self._loop is not None:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(self._serial)
            with self._sending:  # not while MAVSDK's thread writes to it
                with contextlib.suppress(OSError):
                    os.close(self._serial)
                self._serial = None
        if self._link is not None:
            if self._loop is not None:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(self._link.fileno())
            with self._sending:  # not while MAVSDK's thread sends on it
                self._link.close()
                self._link = None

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
    def send(self, data: bytes, *, sign: bool = True) -> None:
        """Frames to the link: signed when there is a key (and `sign`), as they are otherwise.
        MAVSDK calls this on its own thread (`attach`): it must never raise."""
        with self._sending:
            if (self._link is None and self._serial is None) or self._native is not None:
                return  # closed, or the native path sends (MAVSDK calls it directly)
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
            for peer in self._peer_list:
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
        with self._sending:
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
