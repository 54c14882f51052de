"""A serial link (USB, telemetry radio) for the signing relay, without pyserial.

The port is opened non-blocking in raw mode at the URL's baud rate (termios, POSIX) so that the
relay's event loop can read it with `add_reader`, like its UDP sockets. A serial link is a byte
stream: `StreamFramer` cuts it into whole MAVLink frames, skipping bytes between frames.
"""

from __future__ import annotations

import os
import termios
import tty

from rtlctl.base import mavsign

DEFAULT_BAUD = 57600
MAX_CARRY = 4096  # bytes kept between reads while a frame is incomplete


def parse_serial(url: str) -> tuple[str, int, bool]:
    """serial:///dev/ttyUSB0:57600 → (path, baud, flow control)."""
    scheme, rest = url.split("://", 1)
    path, _sep, baud = rest.rpartition(":")
    if not path or not baud.isdigit():
        path, baud = rest, str(DEFAULT_BAUD)
    return path, int(baud), scheme == "serial_flowcontrol"


def open_serial(path: str, baud: int, flow_control: bool) -> int:
    """A non-blocking raw file descriptor; OSError when the device cannot be opened."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, f"B{baud}", None)
        if speed is not None:
            attrs[4] = attrs[5] = speed
        if flow_control:
            attrs[2] |= termios.CRTSCTS
        else:
            attrs[2] &= ~termios.CRTSCTS
        attrs[2] |= termios.CLOCAL | termios.CREAD
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        termios.tcflush(fd, termios.TCIFLUSH)  # what queued while nobody read is stale
    except (OSError, termios.error) as exc:
        os.close(fd)
        raise OSError(getattr(exc, "errno", None) or 0, f"not a serial port: {exc}") from None
    return fd


class StreamFramer:
    """Whole MAVLink frames out of a byte stream, across reads."""

    def __init__(self) -> None:
        self._carry = b""

    def feed(self, data: bytes) -> list[bytes]:
        buf = self._carry + data
        frames: list[bytes] = []
        i, n = 0, len(buf)
        while i < n:
            v2, v1 = buf.find(b"\xfd", i), buf.find(b"\xfe", i)
            starts = [p for p in (v2, v1) if p >= 0]
            if not starts:
                i = n
                break
            j = min(starts)
            header = mavsign.HEADER_V2 if buf[j] == mavsign.STX_V2 else mavsign.HEADER_V1
            if j + header > n:
                i = j
                break
            end = j + header + buf[j + 1] + 2
            if buf[j] == mavsign.STX_V2 and buf[j + 2] & mavsign.IFLAG_SIGNED:
                end += mavsign.SIGNATURE_LEN
            if end > n:
                i = j
                break
            frames.append(buf[j:end])
            i = end
        self._carry = buf[i:][-MAX_CARRY:]
        return frames
