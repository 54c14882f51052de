"""`connect()` and `Vehicle`: the one place rtlctl turns a URL into a live, typed vehicle.

Shape (like httpx): a small typed API in domain names over MAVSDK 4 as the transport. Shutdown is
the delicate part (mavsdk4-notes.md pitfalls 1 and 5): telemetry is taken by callback (no async
streams left open), blocking calls run on daemon threads (an abandoned call cannot keep the
process alive), and `destroy()` runs last, after every subscription is released.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncGenerator
from dataclasses import dataclass
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.plugins.action import Action
from mavsdk.plugins.info import Info, InfoError
from mavsdk.plugins.param import Param

from rtlctl.base.errors import NoVehicleError, RefusedError
from rtlctl.base.mavmodes import hold_mode_for
from rtlctl.base.paramcodec import ParamType
from rtlctl.base.snapshot import FlightMode, Snapshot
from rtlctl.vehicle import actions, logsink
from rtlctl.vehicle import params as params_mod
from rtlctl.vehicle._threads import call_blocking
from rtlctl.vehicle.decode import (
    AutopilotName,
    VehicleType,
    autopilot_name,
    flight_sw_version_from_parts,
    release_string,
    vehicle_type_from_mav_type,
)
from rtlctl.vehicle.params import ParamValue
from rtlctl.vehicle.requests import request_message
from rtlctl.vehicle.signing.relay import LinkStats
from rtlctl.vehicle.telemetry import TelemetryCache

INFO_WAIT_S = 3.0  # MAVSDK asks for AUTOPILOT_VERSION every 2 s until answered
VERSION_ASK_S = 0.3  # AUTOPILOT_VERSION asked again this often while info() waits
REFUSAL_STREAMS = ("heartbeat", "position", "home", "gps_info", "landed_state")
STATE_STREAMS = (*REFUSAL_STREAMS, "battery")
MSG_ID_AUTOPILOT_VERSION = 148

_MAVSDK_AUTOPILOT = {1: 12, 2: 3}  # mavsdk.Autopilot → MAV_AUTOPILOT
_MAVSDK_VEHICLE: dict[int, VehicleType] = {2: "fw", 3: "mc"}  # mavsdk.Vehicle → ours


@dataclass(frozen=True)
class VehicleInfo:
    vehicle_type: VehicleType
    autopilot: AutopilotName
    flight_sw_version: int | None  # AUTOPILOT_VERSION.flight_sw_version; None: never answered
    release: str | None  # "1.16.0"; None when flight_sw_version is None
    sysid: int
    mav_type: int | None  # HEARTBEAT.type; None if no raw heartbeat was decoded yet


class Vehicle:
    """A connected autopilot. Create it with `connect()`, never directly.

    The one seam between rtlctl and a vehicle: every flow (return, watch, their fleet forms,
    status, check, demo, the fallback) takes a `Vehicle` and uses only its public methods; a
    flow that needs more of MAVSDK gets a typed method here (docs/vehicle-seam.md).

    Sibling modules inside `rtlctl/vehicle/` only (param_batch.py, offboard.py) may use the raw
    MAVSDK objects `vehicle.mavsdk` (mavsdk.asyncio.Mavsdk) and `vehicle.system`
    (mavsdk.asyncio.System) to build their own plugins, e.g. `OffboardAsync(vehicle.system)` or
    `MavlinkDirectAsync(vehicle.system)`. They must release whatever they open (aclose streams,
    stop offboard) before the `async with connect(...)` block ends; the loop's default executor is
    a daemon one (see _threads.py), so their in-flight calls cannot hang the exit. Nothing outside
    `rtlctl/vehicle/` touches these.
    """

    def __init__(self, url: str, mavsdk: Mavsdk, system: System, sysid: int) -> None:
        self.url = url
        self.mavsdk = mavsdk
        self.system = system
        self.sysid = sysid
        raw = system._system
        self._loop = asyncio.get_running_loop()
        self._telemetry = TelemetryCache(raw, sysid, self._loop)
        self._action = Action(raw)
        self._param = Param(raw)
        self._info = Info(raw)
        self._closed = False
        self.link_stats: LinkStats | None = None  # the signing relay's counts (fleet.py sets it)

    # -- identity -----------------------------------------------------------------------------
    async def info(self, wait_s: float = INFO_WAIT_S) -> VehicleInfo:
        """Who this is; waits (bounded) for AUTOPILOT_VERSION and a raw HEARTBEAT.

        Connecting asked for the HEARTBEAT and listened until it came (vehicle/fleet.py), so
        the wait here is for AUTOPILOT_VERSION, which MAVSDK asks for on discovery.
        """
        deadline = time.monotonic() + wait_s
        version: Any = None
        raw = self.system._system
        ask_at = time.monotonic() + VERSION_ASK_S
        while True:
            raw_sw = self._telemetry.flight_sw_version
            if raw_sw is None and wait_s > 0 and time.monotonic() >= ask_at:
                # MAVSDK asks again only every 2 s: on a lossy link ask sooner ourselves
                request_message(self._telemetry.direct, self.sysid, MSG_ID_AUTOPILOT_VERSION)
                ask_at = time.monotonic() + VERSION_ASK_S
            hb = self._telemetry.heartbeat
            if (raw_sw is not None and hb is not None) or time.monotonic() >= deadline:
                break
            await asyncio.sleep(0.005)
        if raw_sw is None and wait_s > 0:
            try:  # on a worker thread: MAVSDK blocks in it while the version is missing
                version = await call_blocking(self._info.get_version)
            except InfoError:
                version = None
        if hb is not None:
            mav_autopilot = hb.autopilot
        else:
            mav_autopilot = _MAVSDK_AUTOPILOT.get(int(raw.autopilot_type()), 0)
        vtype = vehicle_type_from_mav_type(hb.mav_type if hb is not None else None)
        if vtype is None:
            vtype = _MAVSDK_VEHICLE.get(int(raw.vehicle_type()), "other")
        sw: int | None = raw_sw
        if sw is None and version is not None:
            sw = flight_sw_version_from_parts(
                version.flight_sw_major,
                version.flight_sw_minor,
                version.flight_sw_patch,
                int(version.flight_sw_version_type),
            )
        if sw == 0:
            sw = None
        return VehicleInfo(
            vehicle_type=vtype,
            autopilot=autopilot_name(mav_autopilot),
            flight_sw_version=sw,
            release=release_string(sw) if sw is not None else None,
            sysid=self.sysid,
            mav_type=hb.mav_type if hb is not None else None,
        )

    # -- state --------------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """The latest state, without waiting (fields are None/UNKNOWN until first heard)."""
        return self._telemetry.snapshot()

    async def wait_for_telemetry(self, timeout_s: float = 2.0, *, to_refuse: bool = False
                                 ) -> bool:
        """Wait (bounded) for a heartbeat, position, home, battery and GPS; True if all came.
        `to_refuse`: only what a refusal of Return needs (not the battery, which only informs
        and which PX4 streams at 1 Hz on a ground-station link)."""
        return await self._telemetry.wait_for(
            REFUSAL_STREAMS if to_refuse else STATE_STREAMS, timeout_s)

    async def snapshots(self, rate_hz: float) -> AsyncGenerator[Snapshot, None]:
        """The latest snapshot every 1/rate_hz s (never a backlog: a slow reader skips states)."""
        period = 1.0 / max(rate_hz, 0.01)
        next_t = time.monotonic()
        while not self._closed:
            yield self._telemetry.snapshot()
            next_t += period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > period:
                next_t = time.monotonic()

    def status_texts(self, *, backlog: bool = False) -> AsyncGenerator[str, None]:
        """STATUSTEXT lines from now on (with backlog=True also those kept since connecting)."""
        return self._telemetry.status_texts(backlog=backlog)

    # -- actions ------------------------------------------------------------------------------
    def ask_heartbeat(self) -> None:
        """REQUEST_MESSAGE for a HEARTBEAT (fire and forget): the mode now, not within 1 s."""
        request_message(self._telemetry.direct, self.sysid, 0)

    async def return_to_launch(self) -> None:
        await actions.run_action(self._action, "Return", "return_to_launch")

    def custom_mode(self) -> int | None:
        """The last HEARTBEAT.custom_mode as sent (None before one): for the autopilot's own mode
        name where rtlctl's FlightMode is a translation (ArduCopter)."""
        hb = self._telemetry.heartbeat
        return hb.custom_mode if hb is not None else None

    def _hold_mode(self) -> tuple[str, int] | None:
        hb = self._telemetry.heartbeat
        return hold_mode_for(hb.autopilot) if hb is not None else None

    async def hold(self) -> None:
        """Hold position. On ArduCopter that is LOITER: MAVSDK's hold() sends BRAKE there, after
        which arming is refused until GUIDED (ardupilot-reference.md)."""
        own = self._hold_mode()
        if own is not None:
            await actions.set_custom_mode(self._telemetry.direct, self.sysid, *own)
            return
        await actions.run_action(self._action, "Hold", "hold")

    async def land(self) -> None:
        await actions.run_action(self._action, "Land", "land")

    async def arm(self) -> None:
        await actions.run_action(self._action, "arm", "arm")

    async def disarm(self) -> None:
        await actions.run_action(self._action, "disarm", "disarm")

    async def takeoff(self, alt_m: float | None = None) -> None:
        """Take off to MIS_TAKEOFF_ALT, or to `alt_m` above home (MIS_TAKEOFF_ALT untouched)."""
        if alt_m is None:
            await actions.run_action(self._action, "takeoff", "takeoff")
            return
        snap = self._telemetry.snapshot()
        heading = self._telemetry.heading_deg()
        if snap.home is None or snap.position is None or heading is None:
            raise RefusedError(
                "takeoff to a given altitude needs the position, heading and home, which the "
                "vehicle has not sent yet; wait for GPS/home, or take off without an altitude"
            )
        await actions.takeoff_to(
            self._telemetry.direct,
            self.sysid,
            snap.position.lat_deg,
            snap.position.lon_deg,
            snap.home.alt_amsl_m + alt_m,
            heading,
        )

    async def goto(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float, yaw_deg: float = math.nan
    ) -> None:
        await actions.run_action(
            self._action, "goto", "goto_location", lat_deg, lon_deg, alt_amsl_m, yaw_deg
        )

    async def transition_to_multicopter(self) -> None:
        await actions.run_action(
            self._action, "transition to multicopter", "transition_to_multicopter"
        )

    async def transition_to_fixedwing(self) -> None:
        await actions.run_action(
            self._action, "transition to fixed-wing", "transition_to_fixedwing"
        )

    async def set_mode(self, mode: FlightMode) -> None:
        """DO_SET_MODE for PX4's MANUAL, ALTCTL, POSCTL, HOLD, RETURN or LAND."""
        await actions.set_mode(self._telemetry.direct, self.sysid, mode)

    async def set_position_mode(self) -> None:
        """The pilot's position-holding mode: PX4's Position, ArduCopter's LOITER."""
        if self._hold_mode() is not None:
            await self.hold()
            return
        await self.set_mode(FlightMode.POSCTL)

    # -- parameters ---------------------------------------------------------------------------
    async def get_param(self, name: str, type_: ParamType | None = None) -> ParamValue:
        return await params_mod.get_param(self._param, name, type_)

    async def set_param(self, name: str, value: float | int, type_: ParamType) -> None:
        await params_mod.set_param(self._param, name, value, type_)

    async def read_params(self, names: tuple[str, ...]) -> tuple[dict[str, ParamValue], list[str]]:
        """The named parameters (typed) and the names this autopilot lacks, without the 3 s
        per-missing-name wait of a plain get_param."""
        return await params_mod.read_params(self._param, self._telemetry.direct, self.sysid, names)

    async def get_all_params(self) -> dict[str, ParamValue]:
        return await params_mod.get_all_params(self._param)

    # -- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        """Release subscriptions; the Mavsdk instance is destroyed by connect()."""
        if self._closed:
            return
        self._closed = True
        self._telemetry.close()


def quiet_configuration() -> Configuration:
    logsink.install()
    return Configuration.create_with_component_type(ComponentType.GROUND_STATION)


def no_vehicle_error(url: str, timeout_s: float) -> NoVehicleError:
    return NoVehicleError(
        f"no vehicle heard on {url} within {timeout_s:g} s: check that it is powered and sending "
        "MAVLink to that port, or pass the right --connect URL (e.g. udpin://0.0.0.0:14550 for a "
        "GCS link); `rtlctl sim` starts a simulated one"
    )


def forwarding_off() -> Any:
    from mavsdk.asyncio import ForwardingOption

    return ForwardingOption.OFF
