"""The sim's answer to MAV_CMD_REQUEST_MESSAGE(AVAILABLE_MODES), decoded as any GCS would.

In-process sim, raw pymavlink ground station (development dialect: it knows message 435).
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import development as mav

from rtlctl.sim import SimConfig, Simulator
from tests.ports import free_udp_port

RTL_CUSTOM_MODE = (4 << 16) | (5 << 24)
OFFBOARD_CUSTOM_MODE = 6 << 16


class Gcs:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.mav: Any = mav.MAVLink(None, srcSystem=245, srcComponent=190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None

    def _read(self, until: float) -> list[Any]:
        self.sock.settimeout(max(0.01, until - time.monotonic()))
        try:
            buf, addr = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        self.peer = addr
        return [m for m in (self.mav.parse_buffer(buf) or []) if m.get_type() != "BAD_DATA"]

    def wait_peer(self, timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.peer is None and time.monotonic() < deadline:
            self._read(deadline)
        assert self.peer is not None, "the sim sent nothing"

    def request_modes(self, index: int = 0, timeout_s: float = 5.0) -> tuple[list[Any], int]:
        """AVAILABLE_MODES received before the COMMAND_ACK, and the ack's result."""
        assert self.peer is not None
        cmd = mav.MAVLink_command_long_message(
            1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 435, index, 0, 0, 0, 0, 0
        )
        self.sock.sendto(cmd.pack(self.mav), self.peer)
        modes: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self._read(deadline):
                if m.get_type() == "AVAILABLE_MODES":
                    modes.append(m)
                elif m.get_type() == "COMMAND_ACK" and m.command == mav.MAV_CMD_REQUEST_MESSAGE:
                    return modes, int(m.result)
        raise AssertionError("no COMMAND_ACK for REQUEST_MESSAGE(AVAILABLE_MODES)")


@contextmanager
def gcs_for(**cfg: Any) -> Iterator[Gcs]:
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        sim = Simulator(SimConfig(gcs_ports=(port,), speedup=10, log=lambda _l: None, **cfg))
        sim.start()
        try:
            gcs = Gcs(sock)
            gcs.wait_peer()
            yield gcs
        finally:
            sim.stop()


def by_custom(modes: list[Any]) -> dict[int, Any]:
    return {int(m.custom_mode): m for m in modes}


def test_px4_1_16_lists_every_mode_with_return_as_safe_recovery() -> None:
    with gcs_for(vehicle="mc") as gcs:
        modes, result = gcs.request_modes()
    assert result == mav.MAV_RESULT_ACCEPTED
    assert len(modes) == 25  # 17 internal nav states + 8 external-mode slots
    assert [m.mode_index for m in modes] == list(range(1, 26))
    assert {m.number_modes for m in modes} == {25}
    rtl = by_custom(modes)[RTL_CUSTOM_MODE]
    assert rtl.standard_mode == 5  # MAV_STANDARD_MODE_SAFE_RECOVERY
    assert rtl.mode_name == ""  # standard modes carry no name
    assert rtl.properties & 2 == 0  # selectable
    offboard = by_custom(modes)[OFFBOARD_CUSTOM_MODE]
    assert offboard.standard_mode == 0 and offboard.mode_name == "Offboard"
    position = by_custom(modes)[3 << 16]
    assert position.standard_mode == 1  # POSITION_HOLD on a multicopter
    externals = [m for m in modes if m.mode_name == "(Mode not available)"]
    assert len(externals) == 8 and all(m.properties & 2 for m in externals)


def test_px4_1_15_uses_the_older_standard_mode_numbers() -> None:
    with gcs_for(vehicle="fw", px4_version="1.15") as gcs:
        modes, result = gcs.request_modes()
    assert result == mav.MAV_RESULT_ACCEPTED
    custom = by_custom(modes)
    assert custom[RTL_CUSTOM_MODE].standard_mode == 5  # then MAV_STANDARD_MODE_RETURN_HOME
    assert custom[(4 << 16) | (4 << 24)].standard_mode == 7  # Mission was 7 before 1.16
    assert custom[3 << 16].standard_mode == 0 and custom[3 << 16].mode_name == "Position"


def test_no_rtl_omits_return_and_keeps_indices_contiguous() -> None:
    with gcs_for(vehicle="mc", no_rtl=True) as gcs:
        modes, result = gcs.request_modes()
        one, one_result = gcs.request_modes(index=6)
        beyond, beyond_result = gcs.request_modes(index=25)
    assert result == mav.MAV_RESULT_ACCEPTED
    assert len(modes) == 24 and [m.mode_index for m in modes] == list(range(1, 25))
    assert RTL_CUSTOM_MODE not in by_custom(modes)
    assert all(m.standard_mode != 5 for m in modes)
    assert OFFBOARD_CUSTOM_MODE in by_custom(modes)
    assert one_result == mav.MAV_RESULT_ACCEPTED and len(one) == 1
    assert one[0].mode_index == 6 and one[0].custom_mode == modes[5].custom_mode
    assert beyond_result == mav.MAV_RESULT_DENIED and beyond == []


@pytest.mark.parametrize("release", ["1.13", "1.11"])
def test_releases_before_1_15_deny_the_request(release: str) -> None:
    with gcs_for(vehicle="mc", px4_version=release) as gcs:
        modes, result = gcs.request_modes()
    assert modes == [] and result == mav.MAV_RESULT_DENIED  # PX4: no such stream → DENIED
