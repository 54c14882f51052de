"""COMMAND_LONG built for MavlinkDirect: the read-only requests rtlctl makes beside MAVSDK's
plugins (REQUEST_MESSAGE, SET_MESSAGE_INTERVAL), in one place so every one has the same shape."""

from __future__ import annotations

import contextlib
import json
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
AUTOPILOT_COMPONENT = 1


def command_long(sysid: int, command: int, *params: float) -> MavlinkMessage:
    """COMMAND_LONG to the autopilot component of `sysid`; missing params are 0."""
    values = [float(p) for p in params] + [0.0] * (7 - len(params))
    fields: dict[str, Any] = {
        "target_system": sysid, "target_component": AUTOPILOT_COMPONENT, "command": command,
        "confirmation": 0,
    }
    fields |= {f"param{i + 1}": v for i, v in enumerate(values[:7])}
    return MavlinkMessage("COMMAND_LONG", 0, 0, sysid, AUTOPILOT_COMPONENT, json.dumps(fields))


def send(direct: MavlinkDirect, message: MavlinkMessage) -> None:
    """Fire and forget (MavlinkDirect queues the datagram): what arrives is what counts."""
    with contextlib.suppress(Exception):
        direct.send_message(message)


def request_message(direct: MavlinkDirect, sysid: int, msg_id: int, param2: float = 0.0) -> None:
    send(direct, command_long(sysid, MAV_CMD_REQUEST_MESSAGE, msg_id, param2))
