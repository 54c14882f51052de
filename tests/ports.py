"""The one picker of UDP ports for tests, in a module of its own: pytest imports conftest.py
as `conftest` and the tests import it as `tests.conftest`, two copies in one process, and a
picker in each would keep two records of the ports handed out (and a process's own lock on a
port's byte does not stop it taking the byte again). Here there is one, whoever imports it.

Also what MAVSDK reads on its own while it connects, which tests that assert "nothing but
reads was sent" allow."""

from __future__ import annotations

import fcntl
import os
import random
import socket
import tempfile
import threading
from pathlib import Path
from typing import IO

# Read-only requests made while connecting: MAVSDK's own (AUTOPILOT_VERSION, by
# REQUEST_MESSAGE and, when that is not answered in time on a loaded machine, by the older
# REQUEST_AUTOPILOT_CAPABILITIES; HOME_POSITION; the EXTENDED_SYS_STATE rate) and rtlctl's
# (HEARTBEAT and a PX4's clock messages, asked for instead of waited for).
READ_COMMANDS = frozenset({"MAV_CMD_REQUEST_MESSAGE", "MAV_CMD_SET_MESSAGE_INTERVAL",
                           "MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES"})

_handed_out: set[int] = set()
_port_lock = threading.Lock()


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now and handed out to no other test: not before in
    this process, nor by another xdist worker or another test run on this machine. A port is
    free between the pick and the bind of the rtlctl that listens on it (the sim already sends
    to it), and again while a test runs one rtlctl after another against one sim; two sims
    sending to one port made a test talk to another test's fleet (CI). So the claim is a lock
    on the port's byte of one shared file, held until this process exits, and the port lies
    below the kernel's ephemeral range: no socket that binds port 0 or sends unbound (MAVSDK's,
    pymavlink's, every sim's) can be given it in those gaps (CI: `plan` met BIND_ERROR on a
    picked port taken so), and above PX4's and ArduCopter's SITL ports."""
    low, high = _PICK_RANGE
    for _ in range(400):
        port = _pick.randrange(low, high)
        with _port_lock:
            if port in _handed_out or not bindable(port) or not _claim(port):
                continue
            _handed_out.add(port)
            return port
    raise RuntimeError(f"no free UDP port on 127.0.0.1 in {low}-{high - 1}")


def _below_ephemeral() -> tuple[int, int]:
    """20000 up to the ephemeral range's start (Linux: ip_local_port_range, 32768 by default;
    elsewhere 49152, IANA's)."""
    try:
        start = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        start = 49152
    if start <= 21000:
        raise RuntimeError(f"the ephemeral port range starts at {start}: tests need 20000-21000 "
                           "free of it (sysctl net.ipv4.ip_local_port_range)")
    return 20000, start


_PICK_RANGE = _below_ephemeral()
_pick = random.SystemRandom()


def bindable(port: int, address: str = "127.0.0.1") -> bool:
    """Nobody holds UDP `port` on `address` now (a bind that is let go at once)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((address, port))
        except OSError:
            return False
    return True


_claims: IO[bytes] | None = None  # the shared file whose byte N is port N's claim


def claim_port(port: int) -> bool:
    """Claim a port this process bound itself (held until it exits), as free_udp_port does."""
    with _port_lock:
        _handed_out.add(port)
        return _claim(port)


def _claim(port: int) -> bool:
    global _claims
    if _claims is None:
        _claims = open(Path(tempfile.gettempdir()) / "rtlctl-test-udp-ports.lock", "a+b")  # noqa: SIM115 - held for the process
    try:
        fcntl.lockf(_claims.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB, 1, port, os.SEEK_SET)
    except OSError:
        return False  # another worker or run has it
    return True
