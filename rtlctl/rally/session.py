"""The `rally set` / `rally get` / `rally clear` workflows against a connected vehicle.

As with set-params, the order is the point: the file is read and every value checked before
connecting; what needs the vehicle (its home, for points given from home) is checked before the
first MISSION_COUNT; the crew sees the change and agrees; only then the all-or-nothing upload
runs. The CLI only parses options and renders what comes back.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

from rtlctl.base.errors import LinkLostError, RefusedError, UsageError
from rtlctl.base.waypoints import MissionType, RallyPoint
from rtlctl.core.autopilots import PX4, Command, describe, require
from rtlctl.core.px4_release import px4_quirks
from rtlctl.params.session import release_of
from rtlctl.rally.files import Home, RallyFile, read_rally_file
from rtlctl.rally.upload import BUSY_RESULTS, RallyReport, Result, execute
from rtlctl.rally.validate import (
    RALLY_CAPACITY,
    check_whole_metres_above_home,
    mismatch,
    point_warnings,
    resolve_points,
    unsafe_frame_warnings,
)
from rtlctl.vehicle import Vehicle, VehicleInfo, connect
from rtlctl.vehicle import mission as vmission

T = TypeVar("T")
HOME_WAIT_S = 2.0
RETRY_MIN_LEFT_S = 0.5  # not worth starting a transfer again with less time than this
_PROBE_HOME: Home = (0.0, 0.0, 0.0)  # only to range-check points given from home, offline


class _UploadDone(Exception):
    """The vehicle confirmed the upload MAVSDK gave up on."""


class VehicleRallyIO:
    """`RallyIO` over MAVSDK's MissionRaw. Each operation keeps trying for `timeout_s`: MAVSDK
    gives a transfer up after a few lost messages (measured: often at 20 % loss and 100 ms),
    and both a download and a re-upload of the same list are safe to repeat."""

    def __init__(self, vehicle: Vehicle, timeout_s: float) -> None:
        self.vehicle = vehicle
        self.timeout_s = timeout_s
        self.retries = 0  # transfers started again after a timeout (for the bench)
        self.acked_by_probe = 0  # uploads found complete after MAVSDK's TIMEOUT (the bench)

    async def _retrying(self, what: str, make: Callable[[], Awaitable[T]],
                        before_retry: Callable[[], Awaitable[None]] | None = None) -> T:
        deadline = time.monotonic() + self.timeout_s
        while True:
            left = deadline - time.monotonic()
            try:
                result: T = await vmission.with_deadline(make(), max(left, 0.1), what)
                return result
            except vmission.MissionLinkLostError:
                if deadline - time.monotonic() < RETRY_MIN_LEFT_S:
                    raise
                if before_retry is not None:  # only after MAVSDK really ran the transfer
                    await before_retry()
            except vmission.MissionRefusedError as exc:
                if exc.result != "BUSY" or deadline - time.monotonic() < RETRY_MIN_LEFT_S:
                    raise
                await asyncio.sleep(0.5)  # MAVSDK still finishing an abandoned transfer
            self.retries += 1

    async def download(self) -> tuple[RallyPoint, ...]:
        return await self._retrying(
            "reading the rally points", lambda: vmission.download_rally_points(self.vehicle))

    async def upload(self, points: Sequence[RallyPoint]) -> None:
        if not points:
            await vmission.clear_rally_points(self.vehicle, self.timeout_s)
            return
        # PX4 stays in a download whose final ACK was lost for 5 s and answers a MISSION_COUNT
        # with ERROR meanwhile; a cancel from us ends only a transfer it runs with us, and is
        # ignored when it is idle (mavlink_mission.cpp).
        await self._end_stale_upload()
        try:
            await self._retrying(
                "writing the rally points",
                lambda: vmission.upload_rally_points(self.vehicle, points),
                lambda: self._after_upload_timeout(points))
        except _UploadDone:
            return
        except vmission.MissionRefusedError as exc:
            if exc.result in BUSY_RESULTS:  # a stale transfer on the vehicle: end it, so the
                await self._end_stale_upload()  # caller's retry finds PX4 idle
            raise

    async def _after_upload_timeout(self, points: Sequence[RallyPoint]) -> None:
        """MAVSDK reports TIMEOUT also when only the final ACK was lost (it never repeats the
        last item, so PX4 never acks again): ask the vehicle before uploading again."""
        if await vmission.probe_rally_upload_done(self.vehicle, points):
            self.acked_by_probe += 1
            raise _UploadDone
        await self._end_stale_upload()

    async def _end_stale_upload(self) -> None:
        """After MAVSDK gave up mid-transfer PX4 still waits for the next item, or for the final
        ACK of a download (and answers a new MISSION_COUNT with ERROR): tell it the transfer
        is cancelled."""
        await vmission.cancel_vehicle_transfer(self.vehicle, int(MissionType.RALLY))


@dataclass
class RallyContext:
    """What the workflow learnt, for rendering also when it fails."""

    file: RallyFile | None = None
    info: VehicleInfo | None = None
    home: Home | None = None
    previous: tuple[RallyPoint, ...] | None = None
    requested: tuple[RallyPoint, ...] = ()
    origins: tuple[str, ...] = ()
    warnings: list[str] = field(default_factory=list)


Confirm = Callable[[RallyContext], Awaitable[bool]]


def read_and_check(path: str, ctx: RallyContext) -> None:
    """Everything that can be checked without the vehicle (exit 2 before connecting)."""
    ctx.file = read_rally_file(path)
    resolved = resolve_points(ctx.file.specs, _PROBE_HOME)
    ctx.requested, ctx.origins = resolved.points, resolved.origins


def return_safe(point: RallyPoint, info: VehicleInfo | None) -> bool:
    """Whether this vehicle's Return uses the point as stored: on PX4 by its release's rule
    (frame 6 is unusable up to 1.16 only); elsewhere, and with no vehicle, frames 0 and 3."""
    from rtlctl.core.autopilots import autopilot_for

    if info is None or autopilot_for(info.autopilot) is not PX4:
        return point.return_safe
    return point.frame in px4_quirks(release_of(info)).readable_rally_frames


async def vehicle_home(vehicle: Vehicle, wait_s: float = HOME_WAIT_S) -> Home | None:
    """The vehicle's home, waiting (bounded) only for HOME_POSITION, not all telemetry."""
    deadline = time.monotonic() + wait_s
    while True:
        home = vehicle.snapshot().home
        if home is not None:
            return home.lat_deg, home.lon_deg, home.alt_amsl_m
        if time.monotonic() >= deadline:
            return None
        await asyncio.sleep(0.05)


async def run_rally_set(
    path: str, connect_url: str, timeout_s: float, dry_run: bool, ctx: RallyContext,
    confirm: Confirm,
) -> RallyReport:
    read_and_check(path, ctx)
    assert ctx.file is not None
    async with connect(connect_url, timeout_s) as vehicle:
        ctx.info = await vehicle.info()
        autopilot = require(ctx.info, Command.RALLY_SET)
        ctx.home = await vehicle_home(vehicle)
        resolved = resolve_points(ctx.file.specs, ctx.home)
        ctx.requested, ctx.origins = resolved.points, resolved.origins
        if autopilot.rally_whole_m_above_home:
            check_whole_metres_above_home(ctx.requested, ctx.origins, describe(ctx.info))
        ctx.warnings.extend(resolved.notes)
        ctx.warnings.extend(point_warnings(resolved.points, ctx.home, release_of(ctx.info),
                                           resolved.origins))
        io = VehicleRallyIO(vehicle, timeout_s)
        try:
            ctx.previous = await io.download()
        except LinkLostError as exc:
            raise LinkLostError(f"{exc.message}; nothing was written") from None
        quirks = px4_quirks(release_of(ctx.info)) if autopilot is PX4 else None
        if mismatch(ctx.requested, ctx.previous, quirks) is None:
            return RallyReport(Result.NO_CHANGE, f"the vehicle already has these "
                               f"{len(ctx.requested)} rally point(s); nothing written",
                               ctx.requested, ctx.previous, ctx.previous, ctx.warnings)
        if dry_run:
            return RallyReport(Result.DRY_RUN, f"dry run: would replace "
                               f"{len(ctx.previous)} rally point(s) with {len(ctx.requested)}; "
                               "nothing written", ctx.requested, ctx.previous, ctx.previous,
                               ctx.warnings)
        if not await confirm(ctx):
            raise RefusedError("cancelled at the confirmation; nothing was written")
        return await execute(io, ctx.requested, ctx.previous, ctx.warnings, quirks)


async def run_rally_get(
    connect_url: str, timeout_s: float, ctx: RallyContext
) -> tuple[RallyPoint, ...]:
    async with connect(connect_url, timeout_s) as vehicle:
        ctx.info = await vehicle.info()
        autopilot = require(ctx.info, Command.RALLY_GET)
        ctx.home = await vehicle_home(vehicle)
        points = await VehicleRallyIO(vehicle, timeout_s).download()
    ctx.previous = points
    quirks = px4_quirks(release_of(ctx.info)) if autopilot is PX4 else None
    ctx.warnings.extend(unsafe_frame_warnings(points, quirks))
    ctx.warnings.extend(point_warnings(points, ctx.home, release_of(ctx.info)))
    return points


async def run_rally_clear(
    connect_url: str, timeout_s: float, ctx: RallyContext, confirm: Confirm
) -> RallyReport:
    async with connect(connect_url, timeout_s) as vehicle:
        ctx.info = await vehicle.info()
        require(ctx.info, Command.RALLY_CLEAR)
        ctx.home = await vehicle_home(vehicle)
        io = VehicleRallyIO(vehicle, timeout_s)
        ctx.previous = previous = await io.download()
        if not previous:
            return RallyReport(Result.NO_CHANGE, "the vehicle has no rally points; nothing to "
                               "clear", (), previous, previous)
        if not await confirm(ctx):
            raise RefusedError("cancelled at the confirmation; nothing was cleared")
        try:
            await io.upload(())
        except LinkLostError as exc:
            return RallyReport(Result.LINK_LOST, f"{exc.message}; the vehicle has either its "
                               f"{len(previous)} rally point(s) or none: run `rtlctl rally "
                               "get` once the link is back", (), previous, None)
        except RefusedError as exc:
            return RallyReport(Result.REFUSED, f"{exc.message}; the vehicle keeps its "
                               f"{len(previous)} rally point(s)", (), previous, previous)
        try:
            after = await io.download()
        except LinkLostError as exc:
            return RallyReport(Result.LINK_LOST, f"the vehicle acknowledged the clear but "
                               f"reading back failed ({exc.message}); run `rtlctl rally get`",
                               (), previous, None)
        if after:
            return RallyReport(Result.REFUSED, f"the vehicle acknowledged the clear but still "
                               f"holds {len(after)} rally point(s)", (), previous, after)
        return RallyReport(Result.CLEARED, f"cleared {len(previous)} rally point(s) (verified)",
                           (), previous, after)


__all__ = [
    "RALLY_CAPACITY",
    "RallyContext",
    "UsageError",
    "VehicleRallyIO",
    "read_and_check",
    "run_rally_clear",
    "run_rally_get",
    "run_rally_set",
]
