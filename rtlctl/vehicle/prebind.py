"""A udpin:// port bound as the process starts, before the command line or MAVSDK has loaded.

The listen before a command's first write (rtlctl.vehicle.fleet: QUIET_S, SETTLE_S) is wall time
in which a second vehicle on the link must have been heard. The kernel keeps what arrives on a
bound port, so binding it first lets that time run while Python loads the command line and
MAVSDK (about 0.2 s: as long as the listen itself), and `rtlctl return` reaches the vehicle that
much sooner (issue 17). The relay (signing/relay.py) adopts the socket when the command opens
the same URL; a socket not adopted is closed with the process. Nothing is sent on it.

Light on purpose (socket and time only): it runs before anything else is imported.
"""

from __future__ import annotations

import contextlib
import socket
import time

RCVBUF_BYTES = 4 << 20  # as the relay's own: a fleet's stream kept for a few tenths of a second

_bound: dict[tuple[str, int], tuple[socket.socket, float]] = {}


def bind(host: str, port: int) -> None:
    """Bind udpin://host:port now, if it can be; a failure is left for the command to report
    (it binds again, and names what holds the port)."""
    if (host, port) in _bound:
        return
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if sock.fileno() <= 2:  # a standard stream is closed: that number is stdout's to keep
        sock.close()
        return
    try:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        sock.bind((host, port))
        sock.setblocking(False)
    except (OSError, OverflowError, UnicodeError):
        sock.close()
        return
    _bound[(host, port)] = (sock, time.monotonic())


def adopt(host: str, port: int) -> tuple[socket.socket, float] | None:
    """The socket bound for host:port and when, handed over once; None when there is none."""
    return _bound.pop((host, port), None)


def release() -> None:
    """Close what was bound and not adopted (the command ended before opening its link)."""
    while _bound:
        sock, _ = _bound.popitem()[1]
        sock.close()
