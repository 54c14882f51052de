"""Offboard setpoints for the fallback, and the raw evidence that it must stop sending them.

The only module that drives MAVSDK's Offboard plugin. Three choices, each for the fallback's
safety rather than convenience:

- Setpoints go through the plugin's direct (ctypes) `set_position_global` on the event-loop
  thread. The asyncio wrapper (`OffboardAsync`) would push every tick through the executor, a
  thread per call here; a direct call only packs and sends one MAVLink message.
- Stopping is `halt()`: a flag checked before every send, then the plugin is destroyed, which is
  the one way to end MAVSDK's own 20 Hz re-send of the last setpoint without also commanding a
  mode (`stop()` would switch to Hold over the pilot's head; left alone, MAVSDK keeps streaming
  for 3.5 s after the vehicle left Offboard — mavsdk4-notes.md).
- The HEARTBEAT, STATUSTEXT and stick messages are watched on MAVSDK's own threads, so the halt
  happens the moment the evidence arrives, not at the executor's next tick.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from mavsdk.plugins.mavlink_direct import MavlinkDirect
from mavsdk.plugins.offboard import Offboard, OffboardError, PositionGlobalYaw

from rtlctl.base.errors import LinkLostError, RefusedError
from rtlctl.base.mavmodes import MAV_AUTOPILOT_PX4, flight_mode_for
from rtlctl.base.snapshot import FlightMode
from rtlctl.vehicle._threads import call_blocking
from rtlctl.vehicle.decode import px4_flight_mode

if TYPE_CHECKING:
    from rtlctl.vehicle.connection import Vehicle


class Setpoint(Protocol):
    """What is streamed: a global position with an AMSL altitude, and a yaw (the fallback's
    `rtlctl.fallback.setpoints.Setpoint`; declared here so the adapter imports nothing above)."""

    @property
    def lat_deg(self) -> float: ...

    @property
    def lon_deg(self) -> float: ...

    @property
    def alt_amsl_m(self) -> float: ...

    @property
    def yaw_deg(self) -> float: ...

_AMSL = PositionGlobalYaw.AltitudeType.AMSL
_TAKEOVER_TEXTS = ("pilot took over", "took over using sticks")
_OFFBOARD_LOSS_TEXTS = ("no offboard signal", "offboard signal lost", "offboard lost")

_START_REASONS = {
    "NO_SETPOINT_SET": "no setpoint was streaming yet (an rtlctl bug; please report it)",
    "COMMAND_DENIED": "the vehicle denied Offboard (it needs a global position and a setpoint "
    "stream); check its messages",
    "TIMEOUT": "no acknowledgement from the vehicle; check the link",
    "BUSY": "the vehicle is busy with another command; retry",
}


@dataclass(frozen=True)
class HaltCause:
    """What made the link stop sending, with what was known at that moment."""

    kind: str  # "mode", "sticks", "text", "requested"
    mode: FlightMode
    detail: str
    wall_s: float
    heartbeat_gap_s: float  # silence before the heartbeat that carried the new mode
    offboard_loss_text: bool  # the vehicle said its offboard signal was lost
    armed: bool  # as the last heartbeat said


class OffboardLink:
    """One fallback's Offboard stream to one vehicle. Create it in the event loop."""

    def __init__(self, vehicle: Vehicle) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        self._vehicle = vehicle
        self._sysid = vehicle.sysid
        raw = vehicle.system._system
        self._offboard: Offboard | None = Offboard(raw)
        self._direct = MavlinkDirect(raw)
        self._lock = threading.Lock()
        self._halted = False
        self.halt_cause: HaltCause | None = None
        self.sent = 0
        self.last_sent_wall_s: float | None = None
        self.mode = FlightMode.UNKNOWN
        self.armed = True
        self._last_hb_wall: float | None = None
        self._allowed: frozenset[FlightMode] | None = None  # None: don't guard the mode yet
        self._expected_exit: frozenset[FlightMode] = frozenset()
        self._stick_guard = False
        self._stick_threshold = 0.3
        self._stick_baseline: tuple[float, ...] | None = None
        self.sticks: tuple[float, ...] | None = None
        self.vehicle_time_s: float | None = None  # GLOBAL_POSITION_INT.time_boot_ms / 1000
        self.texts: deque[str] = deque(maxlen=20)
        self._on_halt: Callable[[], None] | None = None
        self._pos = PositionGlobalYaw(0.0, 0.0, 0.0, 0.0, _AMSL)
        self._handles: list[Any] = []
        for name, callback in (
            ("HEARTBEAT", self._on_heartbeat),
            ("STATUSTEXT", self._on_text),
            ("RC_CHANNELS", self._on_rc_channels),
            ("MANUAL_CONTROL", self._on_manual_control),
            ("GLOBAL_POSITION_INT", self._on_position),
        ):
            with contextlib.suppress(Exception):
                self._handles.append(self._direct.subscribe_message(name, callback))

    # -- guards (set from the event loop) ------------------------------------------------------
    def guard_modes(
        self,
        allowed: frozenset[FlightMode] | None,
        expected_exit: frozenset[FlightMode] = frozenset(),
    ) -> None:
        """Halt as soon as a heartbeat shows a mode outside `allowed`.

        A mode in `expected_exit` (Land, after rtlctl asked for it) halts the stream too, but
        as the plan going on rather than as a takeover.
        """
        with self._lock:
            self._allowed = allowed
            self._expected_exit = expected_exit
            mode = self.mode
        if allowed is not None and mode is not FlightMode.UNKNOWN and mode not in allowed:
            self._halt_from_any_thread("mode", mode, f"vehicle in {mode.value}")

    def guard_sticks(self, enabled: bool, threshold: float = 0.3) -> None:
        """Halt when the sticks move more than `threshold` (normalised) from where they are now."""
        with self._lock:
            self._stick_guard = enabled
            self._stick_threshold = threshold
            # No RC heard yet: the sticks are taken as centred, so the first deflection counts.
            self._stick_baseline = self.sticks if self.sticks is not None else (0.0,) * 4

    def on_halt(self, callback: Callable[[], None]) -> None:
        """Called on the event loop right after any halt (to wake the executor)."""
        self._on_halt = callback

    @property
    def halted(self) -> bool:
        return self._halted

    @property
    def heartbeat_age_s(self) -> float | None:
        hb = self._last_hb_wall
        return None if hb is None else time.monotonic() - hb

    # -- the hot path ------------------------------------------------------------------------
    def send(self, sp: Setpoint) -> bool:
        """Send one setpoint now; False (and nothing sent) once halted."""
        if self._halted:
            return False
        plugin = self._offboard
        if plugin is None:
            return False
        pos = self._pos
        pos.lat_deg = sp.lat_deg
        pos.lon_deg = sp.lon_deg
        pos.alt_m = sp.alt_amsl_m
        pos.yaw_deg = sp.yaw_deg
        try:
            plugin.set_position_global(pos)
        except OffboardError:
            return False  # not connected right now; the next tick tries again
        self.sent += 1
        self.last_sent_wall_s = time.monotonic()
        return True

    # -- commands ----------------------------------------------------------------------------
    async def start(self) -> None:
        """Ask for Offboard (a setpoint must already be streaming)."""
        plugin = self._offboard
        if plugin is None or self._halted:
            raise RefusedError("Offboard not started: the stream was already stopped")
        try:
            await call_blocking(plugin.start)
        except OffboardError as exc:
            name = exc.result.name
            if name in ("NO_SYSTEM", "CONNECTION_ERROR"):
                raise LinkLostError(
                    "Offboard not started: the vehicle is not connected; check the link"
                ) from None
            reason = _START_REASONS.get(name, "check the vehicle's messages")
            raise RefusedError(f"the vehicle refused Offboard ({name}): {reason}") from None

    def halt(self, detail: str = "rtlctl stopped") -> None:
        """Stop every setpoint now (ours and MAVSDK's re-send); commands no mode."""
        self._halt_from_any_thread("requested", self.mode, detail)

    def close(self) -> None:
        """Halt and release the subscriptions; safe twice. Call before the vehicle closes."""
        self.halt("closed")
        self._destroy_plugin()
        for handle in self._handles:
            with contextlib.suppress(Exception):
                self._direct.unsubscribe_message(handle)
        self._handles.clear()

    # -- halting -----------------------------------------------------------------------------
    def _halt_from_any_thread(
        self, kind: str, mode: FlightMode, detail: str, gap: float = 0.0
    ) -> None:
        with self._lock:
            if self._halted:
                return
            self._halted = True
            self.halt_cause = HaltCause(
                kind=kind,
                mode=mode,
                detail=detail,
                wall_s=time.monotonic(),
                heartbeat_gap_s=gap,
                offboard_loss_text=any(
                    t in text.lower() for text in self.texts for t in _OFFBOARD_LOSS_TEXTS
                ),
                armed=self.armed,
            )
        if threading.get_ident() == self._loop_thread:
            self._after_halt()
        else:
            with contextlib.suppress(RuntimeError):  # loop closed: shutting down anyway
                self._loop.call_soon_threadsafe(self._after_halt)

    def _after_halt(self) -> None:
        self._destroy_plugin()
        if self._on_halt is not None:
            self._on_halt()

    def _destroy_plugin(self) -> None:
        plugin, self._offboard = self._offboard, None
        if plugin is not None:
            with contextlib.suppress(Exception):
                plugin.destroy()  # ends MAVSDK's own re-send (OffboardImpl::deinit)

    # -- evidence (MAVSDK threads: never raise, never block) ---------------------------------
    def _fields(self, msg: Any) -> dict[str, Any] | None:
        if msg.system_id != self._sysid or msg.component_id != 1:
            return None
        data = json.loads(msg.fields_json)
        return data if isinstance(data, dict) else None

    def _on_heartbeat(self, msg: Any, _user: Any = None) -> None:
        try:
            fields = self._fields(msg)
            if fields is None:
                return
            autopilot = int(fields.get("autopilot", 0))
            custom = int(fields.get("custom_mode", 0))
            decoded = (px4_flight_mode(custom) if autopilot == MAV_AUTOPILOT_PX4
                       else flight_mode_for(autopilot, custom))
            if decoded is None:
                return
            now = time.monotonic()
            previous = self._last_hb_wall
            self._last_hb_wall = now
            mode = decoded
            self.armed = bool(int(fields.get("base_mode", 0)) & 128)
            self.mode = mode
            allowed = self._allowed
            if allowed is None or mode in allowed or mode is FlightMode.UNKNOWN or self._halted:
                return
            gap = 0.0 if previous is None else now - previous
            kind = "expected" if mode in self._expected_exit else "mode"
            self._halt_from_any_thread(kind, mode, f"vehicle in {mode.value}", gap)
        except Exception:
            pass

    def _on_text(self, msg: Any, _user: Any = None) -> None:
        try:
            fields = self._fields(msg)
            if fields is None:
                return
            text = str(fields.get("text", ""))
            self.texts.append(text)
            low = text.lower()
            if self._allowed is not None and any(t in low for t in _TAKEOVER_TEXTS):
                self._halt_from_any_thread("text", self.mode, text)
        except Exception:
            pass

    def _sticks_update(self, sticks: tuple[float, ...]) -> None:
        self.sticks = sticks
        if not self._stick_guard:
            return
        base = self._stick_baseline or (0.0,) * 4
        threshold = self._stick_threshold
        if any(abs(c - b) > threshold for b, c in zip(base, sticks, strict=False)):
            self._halt_from_any_thread("sticks", self.mode, "the sticks moved")

    def _on_rc_channels(self, msg: Any, _user: Any = None) -> None:
        try:
            fields = self._fields(msg)
            if fields is None or int(fields.get("chancount", 0)) < 4:
                return
            raw = [int(fields.get(f"chan{i}_raw", 0)) for i in range(1, 5)]
            if any(v in (0, 65535) for v in raw):
                return  # channel unused / no RC
            self._sticks_update(tuple((v - 1500) / 500.0 for v in raw))
        except Exception:
            pass

    def _on_manual_control(self, msg: Any, _user: Any = None) -> None:
        try:
            fields = self._fields(msg)
            if fields is None:
                return
            x, y = float(fields.get("x", 0)), float(fields.get("y", 0))
            z, r = float(fields.get("z", 500)), float(fields.get("r", 0))
            self._sticks_update((x / 1000.0, y / 1000.0, (z - 500.0) / 500.0, r / 1000.0))
        except Exception:
            pass

    def _on_position(self, msg: Any, _user: Any = None) -> None:
        try:
            fields = self._fields(msg)
            if fields is not None:
                self.vehicle_time_s = float(fields.get("time_boot_ms", 0)) / 1000.0
        except Exception:
            pass
