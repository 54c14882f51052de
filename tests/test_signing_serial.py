"""Signing over a serial link (the USB cable `signing setup` is meant for): rtlctl opens a
pseudo-terminal as its serial port; a bridge carries the bytes to and from `rtlctl sim`."""

from __future__ import annotations

import contextlib
import os
import selectors
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO, SimFactory
from tests.ports import free_udp_port

pytestmark = pytest.mark.timeout(240)

PASSPHRASE = "usb cable passphrase"


@contextlib.contextmanager
def serial_bridge(gcs_port: int) -> Iterator[str]:
    """A pty whose other end speaks UDP with the sim on `gcs_port`; yields the serial URL."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", gcs_port))
    sock.setblocking(False)
    os.set_blocking(master, False)
    stop = threading.Event()
    peer: list[tuple[str, int]] = []

    def run() -> None:
        sel = selectors.DefaultSelector()
        sel.register(sock, selectors.EVENT_READ, "udp")
        sel.register(master, selectors.EVENT_READ, "pty")
        while not stop.is_set():
            for key, _ in sel.select(0.1):
                with contextlib.suppress(BlockingIOError, OSError):
                    if key.data == "udp":
                        data, addr = sock.recvfrom(65535)
                        peer[:] = [addr]
                        os.write(master, data)
                    else:
                        data = os.read(master, 4096)
                        if peer:
                            sock.sendto(data, peer[0])
        sel.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield f"serial://{path}:57600"
    finally:
        stop.set()
        thread.join(timeout=5)
        sock.close()
        os.close(master)
        os.close(slave)


def _rtlctl(state: Path, *args: str, key: str | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "RTLCTL_SIGNING_KEY"}
    env["XDG_STATE_HOME"] = str(state)
    if key is not None:
        env["RTLCTL_SIGNING_KEY"] = key
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)


def test_setup_over_serial_then_every_command_needs_the_key(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    port = free_udp_port()
    with serial_bridge(port) as url:
        sim = sim_factory(gcs_ports=[port])
        plain = _rtlctl(tmp_path, "status", "--json", "--connect", url)
        assert plain.returncode == 0, plain.stderr
        setup = _rtlctl(tmp_path, "signing", "setup", "--yes", "--key", PASSPHRASE,
                        "--connect", url)
        assert setup.returncode == 0, setup.stderr
        sim.wait_for(r"^signing set up$", 10)
        refused = _rtlctl(tmp_path, "get-params", "--connect", url)
        assert refused.returncode == 11, refused.stderr
        assert "this vehicle signs its messages: pass --signing-key" in refused.stderr
        signed = _rtlctl(tmp_path, "set-params", "--return-alt", "48", "--yes", "--connect",
                         url, key=PASSPHRASE)
        assert signed.returncode == 0, signed.stderr
        assert sim.param("RTL_RETURN_ALT") == 48.0
