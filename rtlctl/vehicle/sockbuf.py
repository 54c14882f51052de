"""Room in MAVSDK's UDP receive buffer for a whole fleet's bursts.

MAVSDK reads its socket on one thread that also runs rtlctl's telemetry callbacks (which need
the GIL); while the event loop holds the GIL, datagrams queue in the kernel, and the default
buffer (about 200 KB, some 160 small datagrams) overflows when twenty vehicles answer a
parameter burst at once — every lost answer then costs a resend timeout. MAVSDK has no option
for the buffer size, so the socket it bound is found among this process's file descriptors
(Linux /proc; elsewhere this does nothing) and given a larger buffer, capped by the kernel's
net.core.rmem_max.
"""

from __future__ import annotations

import contextlib
import os
import socket

RCVBUF_BYTES = 4 << 20


def _udp_port(url: str) -> int | None:
    if not url.startswith("udpin://"):
        return None
    _host, _sep, port = url[len("udpin://"):].rpartition(":")
    return int(port) if port.isdigit() else None


def enlarge_receive_buffer(url: str, size_bytes: int = RCVBUF_BYTES) -> bool:
    """Give the UDP socket listening on `url`'s port a `size_bytes` receive buffer; True if
    one was found. Never raises: a smaller buffer only costs resends."""
    port = _udp_port(url)
    if port is None:
        return False
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return False
    for name in fds:
        with contextlib.suppress(OSError, ValueError, IndexError):
            if not os.readlink(f"/proc/self/fd/{name}").startswith("socket:"):
                continue
            dup = socket.fromfd(int(name), socket.AF_INET, socket.SOCK_DGRAM)
            try:
                address = dup.getsockname()
                if isinstance(address, tuple) and address[1] == port:
                    dup.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size_bytes)
                    return True
            finally:
                dup.close()
    return False
