"""The latest vehicle state, kept current by MAVSDK callbacks and getters, read as a Snapshot.

Why callbacks into a cache instead of async streams: MAVSDK streams don't replay and their queues
are unbounded (mavsdk4-notes.md pitfalls 3-4), so a reader that wants "now" would read stale values
or wait for the next message. The callbacks run on MAVSDK threads and only store references
(atomic under the GIL); nothing here ever blocks them. What changes at 10 Hz (position,
velocity, heading) is read with MAVSDK's getters when a snapshot is taken: a callback per message
costs more CPU than the whole watch loop's own work (see _POLLED). The HEARTBEAT is taken raw
through MavlinkDirect because it is the only source of PX4's exact mode, the MAV_TYPE (VTOL) and the
heartbeat timing used for link-health estimates.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import math
import time
from collections.abc import AsyncGenerator, Callable
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect
from mavsdk.plugins.telemetry import Telemetry

from rtlctl.base.mavmodes import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    flight_mode_for,
    stream_rates_for,
)
from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, Snapshot, VtolState
from rtlctl.vehicle.decode import mavsdk_flight_mode, px4_flight_mode
from rtlctl.vehicle.requests import (
    MAV_CMD_SET_MESSAGE_INTERVAL,
    command_long,
    request_message,
    send,
)

# The slow streams a snapshot needs, and the message that fills each: asked for once when
# missing, so a command need not wait out HOME_POSITION's 0.5 Hz or GPS_RAW_INT's 2 Hz.
_ASK_FOR = {"home": 242, "battery": 147, "gps_info": 24, "raw_gps": 24, "landed_state": 245,
            "in_air": 245, "vtol_state": 245}
STREAM_RETRY_S = 0.3  # ask again for streams that have not started (a lost request: 20 % loss)
_MAVSDK_ARDUPILOT = 2  # mavsdk Autopilot enum
LINK_WINDOW_S = 10.0  # heartbeat-loss estimate window
HEARTBEAT_PERIOD_S = 1.0  # PX4 sends HEARTBEAT at 1 Hz
STATUS_TEXT_BACKLOG = 200

# Subscribed: each callback is a C thread entering Python (about 80 µs of CPU on this machine,
# the GIL handed back and forth), fine for what changes a few times a second. Position, velocity
# and heading change with every GLOBAL_POSITION_INT (10 Hz): those are read with MAVSDK's
# getters when a snapshot is taken instead — a third of the watch loop's CPU when subscribed.
_POLLED = ("position", "velocity_ned", "heading")
_STREAMS = (
    "home",
    "in_air",
    "landed_state",
    "vtol_state",
    "battery",
    "gps_info",
    "raw_gps",
    "flight_mode",
    "armed",
    "status_text",
)


def _finite(value: float) -> float | None:
    return value if value is not None and math.isfinite(value) else None


LOSS_REFRESH_S = 0.5

HDOP_UNKNOWN = 655.35  # GPS_RAW_INT.eph UINT16_MAX (= unknown), as MAVSDK scales it by 1/100


def _hdop(value: float) -> float | None:
    """MAVSDK passes eph=UINT16_MAX through as HDOP 655.35; that means 'not known'."""
    hdop = _finite(value)
    return None if hdop is None or hdop >= HDOP_UNKNOWN - 1e-3 else hdop


def _geo(raw: Any) -> GeoPoint | None:
    if raw is None or _finite(raw.latitude_deg) is None:
        return None
    return GeoPoint(raw.latitude_deg, raw.longitude_deg, raw.absolute_altitude_m)


def _battery(raw: Any) -> tuple[float | None, float | None]:
    if raw is None:
        return None, None
    return _finite(raw.remaining_percent), _finite(raw.voltage_v)


def _gps(raw: Any) -> tuple[int, int]:
    return (0, 0) if raw is None else (int(raw.fix_type), int(raw.num_satellites))


def _raw_hdop(raw: Any) -> float | None:
    return None if raw is None else _hdop(raw.hdop)


def _landed(raw: Any) -> LandedState:
    return LandedState.UNKNOWN if raw is None else LandedState[raw.name]


def _vtol(raw: Any) -> VtolState:
    return VtolState.UNDEFINED if raw is None else VtolState[raw.name]


class Heartbeat:
    """The last HEARTBEAT fields we care about, plus arrival times for the loss estimate."""

    __slots__ = ("autopilot", "base_mode", "custom_mode", "mav_type", "system_status", "time_s")

    def __init__(self, fields: dict[str, Any], time_s: float) -> None:
        self.mav_type = int(fields.get("type", 0))
        self.autopilot = int(fields.get("autopilot", 0))
        self.base_mode = int(fields.get("base_mode", 0))
        self.custom_mode = int(fields.get("custom_mode", 0))
        self.system_status = int(fields.get("system_status", 0))
        self.time_s = time_s


class TelemetryCache:
    """Owns the Telemetry and MavlinkDirect subscriptions of one vehicle."""

    def __init__(self, raw_system: Any, sysid: int, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._sysid = sysid
        self._system = raw_system
        self.telemetry = Telemetry(raw_system)
        self.direct = MavlinkDirect(raw_system)
        self._latest: dict[str, Any] = {}
        self._heartbeat: Heartbeat | None = None
        self._hb_times: collections.deque[float] = collections.deque(maxlen=64)
        self._first_hb_s: float | None = None
        self._text_backlog: collections.deque[str] = collections.deque(maxlen=STATUS_TEXT_BACKLOG)
        self._text_queues: list[asyncio.Queue[str]] = []
        self._handles: list[tuple[Callable[[Any], None], Any]] = []
        self._closed = False
        self._conv: dict[str, tuple[Any, Any]] = {}
        self._loss: tuple[Heartbeat, float, float | None] | None = None
        self._mode: tuple[tuple[Any, Any], FlightMode] | None = None
        # Streams don't replay: seed what MAVSDK already decoded from the discovery heartbeat.
        try:
            self._latest["flight_mode"] = self.telemetry.flight_mode()
            self._latest["armed"] = self.telemetry.armed()
        except Exception:
            pass
        for name in _STREAMS:
            subscribe = getattr(self.telemetry, f"subscribe_{name}")
            unsubscribe = getattr(self.telemetry, f"unsubscribe_{name}")
            self._handles.append((unsubscribe, subscribe(self._store_cb(name))))
        self._handles.append(
            (
                self.direct.unsubscribe_message,
                self.direct.subscribe_message("HEARTBEAT", self._on_heartbeat),
            )
        )
        # AUTOPILOT_VERSION as it arrives, whoever asked for it (MAVSDK's Info plugin only
        # answers after a wait of its own, issue 17)
        self.flight_sw_version: int | None = None
        self._handles.append(
            (
                self.direct.unsubscribe_message,
                self.direct.subscribe_message("AUTOPILOT_VERSION", self._on_version),
            )
        )
        # An autopilot that streams nothing until asked (ArduPilot): ask as soon as it is known
        # to be one, and again while wait_for still misses a stream.
        self._stream_rates: dict[int, float] = {}
        self._rates_decided = False
        self.request_streams()

    @property
    def rates_decided(self) -> bool:
        """Whether the autopilot is known, so that the streams it needs were asked for."""
        return self._rates_decided

    def _decide_stream_rates(self) -> None:
        """Which autopilot this is comes with its first HEARTBEAT, which may follow the first
        message that made MAVSDK list the system (PX4 streams at 10 Hz or more, beats at 1 Hz)."""
        if self._rates_decided:
            return
        hb = self._heartbeat
        if hb is not None:
            mav_autopilot = hb.autopilot
        else:
            try:
                if int(self._system.autopilot_type()) != _MAVSDK_ARDUPILOT:
                    return  # unknown yet, or not ArduPilot: decided once a heartbeat says
            except Exception:
                return
            mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
        self._stream_rates = stream_rates_for(mav_autopilot)
        self._rates_decided = True

    def request_streams(self) -> bool:
        """SET_MESSAGE_INTERVAL for each stream the autopilot needs asking for; fire and forget
        (MavlinkDirect queues the datagram): what arrives is what counts. False while the
        autopilot is still unknown (nothing asked yet)."""
        self._decide_stream_rates()
        for msg_id, hz in self._stream_rates.items():
            send(self.direct, command_long(self._sysid, MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                                           1e6 / hz))
        return self._rates_decided

    # -- callbacks (MAVSDK threads) ---------------------------------------------------------
    def _store_cb(self, name: str) -> Callable[[Any, Any], None]:
        def store(data: Any, _user_data: Any) -> None:
            try:
                self._latest[name] = data
                if name == "status_text":
                    self._on_status_text(data)
            except Exception:
                pass  # never raise into MAVSDK (it would print to stdout)

        return store

    def _on_heartbeat(self, msg: Any, _user_data: Any) -> None:
        try:
            if msg.system_id != self._sysid or msg.component_id != 1:
                return
            now = time.monotonic()
            self._heartbeat = Heartbeat(json.loads(msg.fields_json), now)
            self._hb_times.append(now)
            if self._first_hb_s is None:
                self._first_hb_s = now
        except Exception:
            pass

    def _on_version(self, msg: Any, _user_data: Any) -> None:
        try:
            if msg.system_id == self._sysid and msg.component_id == 1:
                self.flight_sw_version = int(json.loads(msg.fields_json)["flight_sw_version"])
        except Exception:
            pass  # never raise into MAVSDK

    def _on_status_text(self, data: Any) -> None:
        text = str(getattr(data, "text", ""))
        if not text:
            return
        self._text_backlog.append(text)
        for queue in list(self._text_queues):
            try:
                self._loop.call_soon_threadsafe(queue.put_nowait, text)
            except RuntimeError:
                return  # loop closed: we are shutting down

    # -- readers (event loop) -----------------------------------------------------------------
    @property
    def heartbeat(self) -> Heartbeat | None:
        return self._heartbeat

    def has(self, name: str) -> bool:
        if name == "heartbeat":
            return self._heartbeat is not None
        if name in _POLLED:
            return self._position() is not None
        return name in self._latest

    def _position(self) -> Any:
        """MAVSDK's latest position, None until one arrived (its getter gives NaN until then)."""
        try:
            pos = self.telemetry.position()
        except Exception:
            return None
        return pos if _finite(pos.latitude_deg) is not None else None

    def heartbeat_times(self) -> list[float]:
        """Arrival times (monotonic) of the last heartbeats kept, oldest first."""
        return list(self._hb_times)

    def heartbeat_age_s(self, now: float | None = None) -> float | None:
        hb = self._heartbeat
        if hb is None:
            return None
        return max(0.0, (now if now is not None else time.monotonic()) - hb.time_s)

    def link_loss_percent(self, now: float | None = None) -> float | None:
        """Share of the heartbeats expected in the last LINK_WINDOW_S that did not arrive.

        An estimate: it assumes PX4's 1 Hz heartbeat and counts a silent link as 100 % loss.
        """
        if self._first_hb_s is None:
            return None
        now = now if now is not None else time.monotonic()
        start = max(now - LINK_WINDOW_S, self._first_hb_s)
        span = now - start
        if span < 2 * HEARTBEAT_PERIOD_S:
            return 0.0
        received = sum(1 for t in self._hb_times if t >= start)
        expected = span / HEARTBEAT_PERIOD_S
        return round(max(0.0, min(100.0, 100.0 * (1.0 - received / expected))), 1)

    def heading_deg(self) -> float | None:
        if self._closed or self._position() is None:
            return None
        return _finite(self.telemetry.heading().heading_deg)

    def flight_mode(self) -> FlightMode:
        hb = self._heartbeat
        if hb is not None and hb.autopilot == MAV_AUTOPILOT_PX4:
            return px4_flight_mode(hb.custom_mode)
        decoded = flight_mode_for(hb.autopilot, hb.custom_mode) if hb is not None else None
        if decoded is not None:
            return decoded
        if "flight_mode" in self._latest:
            return mavsdk_flight_mode(int(self._latest["flight_mode"]))
        return FlightMode.UNKNOWN

    def _converted(self, name: str, convert: Callable[[Any], Any]) -> Any:
        """`convert(latest value)`, computed again only when MAVSDK delivered a new value:
        most streams change a few times a second while snapshots are taken at 10 Hz."""
        raw = self._latest.get(name)
        done = self._conv.get(name)
        if done is not None and done[0] is raw:
            return done[1]
        value = convert(raw)
        self._conv[name] = (raw, value)
        return value

    def _link(self, now: float) -> tuple[float | None, float | None]:
        """Heartbeat age and loss; the loss (a scan of the last heartbeats) at most twice a
        second or when a heartbeat arrived — it cannot change faster than that."""
        hb = self._heartbeat
        if hb is None:
            return None, None
        cached = self._loss
        if cached is None or cached[0] is not hb or now - cached[1] >= LOSS_REFRESH_S:
            cached = self._loss = (hb, now, self.link_loss_percent(now))
        return max(0.0, now - hb.time_s), cached[2]

    def snapshot(self) -> Snapshot:
        now = time.monotonic()
        latest = self._latest
        pos = None if self._closed else self._position()
        position: GeoPoint | None = None
        alt_rel: float | None = None
        velocity: tuple[float, float, float] | None = None
        if pos is not None:
            position = GeoPoint(pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m)
            alt_rel = _finite(pos.relative_altitude_m)
            vel = self.telemetry.velocity_ned()  # from the same messages as the position
            velocity = (vel.north_m_s, vel.east_m_s, vel.down_m_s)
        hb = self._heartbeat
        armed = bool(hb.base_mode & 128) if hb is not None else bool(latest.get("armed", False))
        battery_percent, battery_v = self._converted("battery", _battery)
        gps_fix, satellites = self._converted("gps_info", _gps)
        connected = bool(self._system.is_connected()) if not self._closed else False
        age, loss = self._link(now)
        return Snapshot(
            time_s=now,
            connected=connected,
            position=position,
            alt_rel_m=alt_rel,
            home=self._converted("home", _geo),
            velocity_ned_m_s=velocity,
            flight_mode=self._converted_mode(),
            armed=armed,
            in_air=bool(latest.get("in_air", False)),
            landed_state=self._converted("landed_state", _landed),
            vtol_state=self._converted("vtol_state", _vtol),
            battery_percent=battery_percent,
            battery_voltage_v=battery_v,
            gps_fix_type=gps_fix,
            satellites=satellites,
            hdop=self._converted("raw_gps", _raw_hdop),
            heartbeat_age_s=age,
            link_loss_percent=loss,
        )

    def _converted_mode(self) -> FlightMode:
        key = (self._heartbeat, self._latest.get("flight_mode"))
        cached = self._mode
        if cached is not None and cached[0][0] is key[0] and cached[0][1] is key[1]:
            return cached[1]
        mode = self.flight_mode()
        self._mode = (key, mode)
        return mode

    def request_messages(self, names: tuple[str, ...]) -> None:
        """REQUEST_MESSAGE, once each, for the messages behind the named streams not heard yet
        (a read: PX4 and ArduPilot answer at once). Fire and forget; the stream comes anyway."""
        wanted = {_ASK_FOR[n] for n in names if n in _ASK_FOR and not self.has(n)}
        for msg_id in sorted(wanted):
            request_message(self.direct, self._sysid, msg_id)

    async def wait_for(self, names: tuple[str, ...], timeout_s: float) -> bool:
        """Wait (bounded) until every named stream delivered once; True if they all did."""
        deadline = time.monotonic() + timeout_s
        next_ask = time.monotonic() + STREAM_RETRY_S
        if not all(self.has(n) for n in names):
            self.request_messages(names)
        while not all(self.has(n) for n in names):
            now = time.monotonic()
            if now >= deadline:
                return False
            if now >= next_ask:
                if self._stream_rates or not self._rates_decided:
                    self.request_streams()
                self.request_messages(names)
                next_ask = now + STREAM_RETRY_S
            await asyncio.sleep(0.005)  # an asked message answers within milliseconds
        return True

    async def status_texts(self, *, backlog: bool = False) -> AsyncGenerator[str, None]:
        """STATUSTEXT lines from now on (or also the kept backlog), one async iterator each."""
        queue: asyncio.Queue[str] = asyncio.Queue(maxsize=0)
        if backlog:
            for text in list(self._text_backlog):
                queue.put_nowait(text)
        self._text_queues.append(queue)
        try:
            while True:
                yield await queue.get()
        finally:
            if queue in self._text_queues:
                self._text_queues.remove(queue)

    def close(self) -> None:
        """Unsubscribe everything; safe to call twice. Runs before Mavsdk.destroy()."""
        if self._closed:
            return
        self._closed = True
        self._text_queues.clear()
        for unsubscribe, handle in self._handles:
            with contextlib.suppress(Exception):
                unsubscribe(handle)
        self._handles.clear()
