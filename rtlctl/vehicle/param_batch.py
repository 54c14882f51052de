"""Raw parameter messages over MAVSDK's mavlink_direct plugin: PARAM_SET and PARAM_REQUEST_READ
out, PARAM_VALUE in — the transport under rtlctl.params.batch's pipelined reads and writes.

Only I/O lives here: building the messages, the subscription, and the hop from MAVSDK's thread
to the event loop (one wake-up per burst of answers). What the answers mean (which request they
answer, whether a write is verified or refused, when to resend) and how a typed value travels
in the float field (rtlctl.base.paramcodec) are decided above, on plain `RawParamValue`s.

mavlink_direct takes and gives fields as JSON, so a float field whose bits are a NaN or an
infinity (PX4's bytewise INT32 of a negative number, for one) cannot be sent: `send_write`
returns False and the caller uses the typed param plugin instead. `open()` returns None when
the plugin is unusable altogether.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage

from rtlctl.vehicle.connection import Vehicle

AUTOPILOT_COMPONENT = 1


@dataclass(frozen=True, slots=True)
class RawParamValue:
    """One PARAM_VALUE from the autopilot, its value field still encoded."""

    name: str
    mav_type: int  # MAV_PARAM_TYPE
    raw: float  # the float field as it travelled


def parse_param_value(fields_json: str) -> RawParamValue | None:
    """A PARAM_VALUE's JSON fields → RawParamValue; None if they are malformed."""
    try:
        fields = json.loads(fields_json)
        return RawParamValue(
            str(fields["param_id"]).rstrip("\x00"),
            int(fields["param_type"]),
            float(fields["param_value"]),
        )
    except (ValueError, KeyError, TypeError):
        return None


class ParamMessages:
    """PARAM_* messages to and from one vehicle's autopilot component.

    `on_values` is called on the event loop with every burst of answers, in arrival order.
    Call close() before the connection ends so the subscription is released."""

    def __init__(self, vehicle: Vehicle, direct: MavlinkDirect,
                 on_values: Callable[[list[RawParamValue]], None]) -> None:
        self._sysid = vehicle.sysid
        self._direct: MavlinkDirect | None = direct
        self._on_values = on_values
        self._loop = asyncio.get_running_loop()
        self._inbox: list[RawParamValue] = []
        self._wake_pending = False
        self._read_msgs: dict[str, MavlinkMessage] = {}
        self._head = (f'{{"target_system":{int(self._sysid)},'
                      f'"target_component":{AUTOPILOT_COMPONENT},"param_id":')
        self.messages_sent = 0
        self._handle = direct.subscribe_message("PARAM_VALUE", self._on_message)

    @classmethod
    def open(cls, vehicle: Vehicle,
             on_values: Callable[[list[RawParamValue]], None]) -> ParamMessages | None:
        """None when mavlink_direct cannot be used on this connection."""
        try:
            return cls(vehicle, MavlinkDirect(vehicle.system._system), on_values)
        except Exception:  # an unusable plugin: the caller falls back to the typed calls
            return None

    def close(self) -> None:
        direct, self._direct = self._direct, None
        if direct is not None:
            with contextlib.suppress(Exception):
                direct.unsubscribe_message(self._handle)
            with contextlib.suppress(Exception):
                direct.destroy()

    # -- receiving (MAVSDK thread → loop) -----------------------------------------------
    def _on_message(self, message: MavlinkMessage, _user: Any) -> None:
        if message.system_id != self._sysid or message.component_id != AUTOPILOT_COMPONENT:
            return
        value = parse_param_value(message.fields_json)
        if value is None:
            return
        self._inbox.append(value)
        if not self._wake_pending:  # one loop wake-up for a burst of answers
            self._wake_pending = True
            with contextlib.suppress(RuntimeError):  # loop already closed
                self._loop.call_soon_threadsafe(self.drain)

    def drain(self) -> None:
        """Deliver what has arrived (the loop calls this; callers may too, to catch up)."""
        self._wake_pending = False
        values, self._inbox = self._inbox, []
        if values:
            self._on_values(values)

    # -- sending ------------------------------------------------------------------------
    def _transmit(self, msg: MavlinkMessage) -> bool:
        direct = self._direct
        if direct is None:
            return False
        try:
            # Queues the datagram and returns at once: no thread hop per message.
            direct.send_message(msg)
        except MavlinkDirectError:
            return False
        self.messages_sent += 1
        return True

    def send_read(self, name: str) -> bool:
        msg = self._read_msgs.get(name)
        if msg is None:  # the same bytes every time: built once per name
            msg = MavlinkMessage("PARAM_REQUEST_READ", 0, 0, self._sysid, AUTOPILOT_COMPONENT,
                                 f'{self._head}{json.dumps(name)},"param_index":-1}}')
            self._read_msgs[name] = msg
        return self._transmit(msg)

    def send_write(self, name: str, raw: float, mav_type: int) -> bool:
        """PARAM_SET with the float field already encoded; False if it cannot be sent."""
        if not math.isfinite(raw):
            return False
        fields = (f'{self._head}{json.dumps(name)},"param_value":{raw!r},'
                  f'"param_type":{int(mav_type)}}}')
        msg = MavlinkMessage("PARAM_SET", 0, 0, self._sysid, AUTOPILOT_COMPONENT, fields)
        return self._transmit(msg)
