"""pymavlink as an independent second ground station on 127.0.0.1: what the vehicle holds,
looked at without rtlctl's or MAVSDK's code."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil


@contextlib.contextmanager
def gcs(port: int) -> Iterator[Any]:
    """A pymavlink connection listening on 127.0.0.1:`port`, once the vehicle's HEARTBEAT came."""
    m: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250,
                                        source_component=190)
    try:
        assert m.wait_heartbeat(timeout=10) is not None
        yield m
    finally:
        m.close()


def read_param(m: Any, name: str, timeout_s: float = 5.0) -> tuple[float, int] | None:
    """PARAM_REQUEST_READ → (the float field as sent, the type); None if never answered.
    Echoes of earlier writes (sent to every link) are drained first."""
    while m.recv_match(blocking=False) is not None:
        pass
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m.mav.param_request_read_send(1, 1, name.encode(), -1)
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        while msg is not None and msg.param_id != name:
            msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if msg is not None:
            return float(msg.param_value), int(msg.param_type)
    return None
