"""Return now: everything between the crew and the trigger, and nothing more (issue 17).

What can refuse is read and judged here, side by side and before the first command: the vehicle
must be connected, armed and in the air (PX4 accepts Return on the ground and then does
nothing, px4-reference.md §8), have a 3D fix and home, and a destination PX4 can use. Then
Return is sent and the mode confirmed from the HEARTBEAT (an ACCEPTED ack does not mean the
vehicle is returning). Whatever only informs is read or loaded after the trigger: the plan's
parameters (rtlctl.flows.planreader), and the dashboard, the recorder and the fallback
(rtlctl.flows.following), whose import (rich among them) is not paid before Return is on its
way.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from rtlctl.base.errors import RefusedError
from rtlctl.base.snapshot import FlightMode, Snapshot, gps_text
from rtlctl.core.autopilots import Command, autopilot_for, require
from rtlctl.core.monitor import distance_to
from rtlctl.core.planning import PlanReport, Start, VehicleFacts, build_report, places_from_snapshot
from rtlctl.core.returnlogic import Rule, ned_from
from rtlctl.flows.gather import StoredPlaces, facts_from_info, read_stored_places
from rtlctl.flows.return_request import FallbackChoice, ReturnRequest

if TYPE_CHECKING:
    from rtlctl.vehicle import Vehicle, VehicleInfo

TELEMETRY_WAIT_S = 3.0  # MAVSDK asks for HOME_POSITION every 2 s until one arrives
# At most this long per download (rally points, mission) before Return is sent: enough for a
# healthy link (one round trip per item), short enough that a bad one does not delay Return.
PRESEND_READ_S = 3.0
ENGAGE_WAIT_S = 4.0  # PX4 sends HEARTBEAT at 1 Hz: a mode change shows within about a second
_AIRFRAME_LABEL = {"mc": "multicopter", "fw": "fixed-wing", "vtol": "VTOL"}
MODE_POLL_S = 0.01  # the mode is looked at this often while it is awaited (a cached value)
Confirm = Callable[[str], Awaitable[bool]]


# --------------------------------------------------------------------------- pure checks

# Every refusal says how to send Return anyway (issue 17 part 5): rtlctl refuses only what it
# knows to be useless or unsafe, and the crew keeps the last word.
ANYWAY_RC = ("to switch to Return anyway, use the RC mode switch or the autopilot's own "
             "ground station")


def return_refusal(snap: Snapshot) -> str | None:
    """Why Return must not be sent now, or None. Nothing is sent when this says no (exit 4)."""
    if not snap.connected:
        return "the vehicle is not connected; check the link and retry"
    if not snap.armed or snap.on_ground:
        state = "disarmed" if not snap.armed else "on the ground"
        return (
            f"the vehicle is {state}: PX4 accepts Return there and does nothing, so rtlctl does "
            f"not send it; take off first ({ANYWAY_RC})"
        )
    missing = []
    if snap.position is None or snap.gps_fix_type < 3:
        missing.append(f"a 3D GPS fix (it has {gps_text(snap)})")
    if snap.home is None:
        missing.append("a home position")
    if missing:
        return (
            "Return needs GPS and a home position: the vehicle lacks "
            + " and ".join(missing)
            + f"; wait for the fix and for home to be set ({ANYWAY_RC})"
        )
    return None


def start_of(snap: Snapshot) -> Start:
    assert snap.position is not None and snap.home is not None
    north, east = ned_from(
        snap.home.lat_deg, snap.home.lon_deg, snap.position.lat_deg, snap.position.lon_deg
    )
    return Start(
        distance_m=distance_to(snap.home, snap.position),
        altitude_m=snap.alt_rel_m if snap.alt_rel_m is not None else 0.0,
        north_m=north,
        east_m=east,
    )


def vehicle_label(facts: VehicleFacts, sysid: int | None = None) -> str:
    parts = [_AIRFRAME_LABEL.get(facts.airframe.value, facts.airframe.value)]
    parts.append(facts.label)
    if sysid is not None:
        parts.append(f"system {sysid}")
    return " · ".join(parts)



class Printer:
    """Where the pre-watch messages go: lines on stderr for people, JSON records on stdout."""

    def __init__(self, as_json: bool) -> None:
        self.as_json = as_json

    def note(self, text: str) -> None:
        if not self.as_json:
            sys.stderr.write(text + "\n")
            sys.stderr.flush()

    def record(self, record: dict[str, Any]) -> None:
        if self.as_json:
            sys.stdout.write(json.dumps(record, allow_nan=False) + "\n")
            sys.stdout.flush()


def plan_report(
    snap: Snapshot,
    facts: VehicleFacts,
    values: dict[str, float],
    rule: Rule | None,
    stored: StoredPlaces | None = None,
) -> PlanReport:
    """The plan from `snap`, to the destination PX4 picks among home and `stored`."""
    places = None
    if stored is not None:
        places = places_from_snapshot(snap, stored.rally_points, stored.mission)
    return build_report(
        start=start_of(snap),
        facts=facts,
        airframe=facts.airframe,
        in_fixed_wing=facts.in_fixed_wing,
        vehicle_params=values,
        profile_params=None,
        rule_override=rule,
        places=places,
    )


async def read_destinations(
    vehicle: Vehicle, facts: VehicleFacts, snap: Snapshot | None, req: ReturnRequest
) -> tuple[StoredPlaces, int | None]:
    """RTL_TYPE and what it reads (rally points, mission), before anything is sent: the unsafe
    destinations of issue 10 item 7 must be found first, by the one fast reader (flows.gather).
    Bounded: Return is never held up long for this (a lost read is a note, not a refusal).
    `--rally FILE` (with `snap`'s home) replaces the vehicle's rally points."""
    stored = await read_stored_places(vehicle, facts.autopilot, req.timeout_s,
                                      limit_s=PRESEND_READ_S)
    if snap is not None:
        stored = with_rally_file(stored, snap, req)
    return stored, stored.rtl_type


def with_rally_file(stored: StoredPlaces, snap: Snapshot, req: ReturnRequest) -> StoredPlaces:
    """`--rally FILE` instead of the vehicle's rally points (an autopilot that cannot store
    them); the file's points from home need the vehicle's home."""
    if req.rally_file is None:
        return stored
    from dataclasses import replace

    from rtlctl.rally.validate import load_rally_points

    home = snap.home
    assert home is not None
    points = load_rally_points(req.rally_file, (home.lat_deg, home.lon_deg, home.alt_amsl_m))
    return replace(stored, rally_points=points)


def destination_hazard(
    snap: Snapshot,
    facts: VehicleFacts,
    rule: Rule | None,
    stored: StoredPlaces,
    rtl_type: int | None,
) -> str | None:
    """One line naming the destination PX4 cannot use (a rally point in frame 6, RTL_TYPE 2
    with no mission), or None."""
    if rtl_type is None:
        return None
    report = plan_report(snap, facts, {"RTL_TYPE": float(rtl_type)}, rule, stored)
    dest = report.destination
    return None if dest is None else dest.hazard



def refuse_unsafe_destination(
    req: ReturnRequest, printer: Printer, snap: Snapshot, facts: VehicleFacts,
    stored: StoredPlaces,
) -> None:
    """A destination PX4 cannot use refuses Return (exit 4, nothing sent) unless the crew
    chose otherwise: rtlctl's fallback flies instead, or Return is sent anyway. A destination
    that could not be checked is only a note: it must not hold up Return."""
    for note in stored.notes:
        printer.note(f"warning: {note}")
    hazard = destination_hazard(snap, facts, req.rule, stored, stored.rtl_type)
    if hazard is None:
        return
    if req.fallback is FallbackChoice.FORCE:
        printer.note(f"warning: {hazard}; rtlctl's fallback flies instead (--fallback force)")
    elif req.accept_unsafe_destination:
        printer.note(f"warning: {hazard}; sending Return anyway (--accept-unsafe-destination)")
    else:
        raise RefusedError(
            f"Return not sent: {hazard}; to send it anyway add --accept-unsafe-destination, "
            "or let rtlctl fly the return with --fallback force"
        )





async def ask(question: str) -> bool:
    import typer

    return bool(await asyncio.to_thread(typer.confirm, question, default=False, err=True))



async def checked_state(
    req: ReturnRequest, vehicle: Vehicle
) -> tuple[VehicleInfo, Snapshot, StoredPlaces]:
    """Identity, state and stored destinations, read side by side (all are reads), then the
    refusals that need only the state. Raises RefusedError (nothing sent) for those."""
    telemetry = asyncio.create_task(
        vehicle.wait_for_telemetry(min(req.timeout_s, TELEMETRY_WAIT_S), to_refuse=True))
    places: asyncio.Task[tuple[StoredPlaces, int | None]] | None = None
    try:
        # Which autopilot this is comes with the HEARTBEAT connect waited for: the reads start
        # on it, beside the wait for AUTOPILOT_VERSION (the release) and the telemetry.
        early = await vehicle.info(wait_s=0.0)
        require(early, Command.FALLBACK if req.fallback is FallbackChoice.FORCE else Command.RETURN)
        places = asyncio.create_task(read_destinations(vehicle, facts_from_info(early), None, req))
        info = await vehicle.info()
        await telemetry
        snap: Snapshot = vehicle.snapshot()
        why = return_refusal(snap)
        if why is not None:
            raise RefusedError(f"Return not sent: {why}")
        stored, _ = await places
    except BaseException:
        for task in (telemetry, places):
            if task is not None and not task.done():
                task.cancel()
                with contextlib.suppress(BaseException):
                    await task
        raise
    return info, snap, with_rally_file(stored, snap, req)



SENT_HEAD_START_S = 0.02  # the Return command leaves before the plan's reads queue behind it
HEARTBEAT_ASK_S = 0.25  # the mode change is asked for, not waited for at PX4's 1 Hz


async def confirm_return(vehicle: Vehicle) -> Snapshot | None:
    """The first snapshot in Return within ENGAGE_WAIT_S. The HEARTBEAT that says so is asked
    for (REQUEST_MESSAGE) every HEARTBEAT_ASK_S instead of awaited at PX4's 1 Hz, so that the
    dashboard starts within a round trip of the mode change (issue 17 part 7)."""
    ask = getattr(vehicle, "ask_heartbeat", None)
    deadline = time.monotonic() + ENGAGE_WAIT_S
    while True:
        if ask is not None:
            ask()
        left = deadline - time.monotonic()
        snap = await wait_for_mode(vehicle, frozenset({FlightMode.RETURN}),
                                   max(0.0, min(HEARTBEAT_ASK_S, left)))
        if snap is not None or left <= HEARTBEAT_ASK_S:
            return snap


NO_SUCH_MODE_WAIT_S = 1.5  # how long the "No such mode" STATUSTEXT may trail the FAILED ack


async def says_no_such_mode(vehicle: Vehicle, custom_mode: int, wait_s: float) -> bool:
    """ArduPilot answers a mode it was built without with FAILED (as for any other refusal) and
    the STATUSTEXT "No such mode N": that text is the only sign Return does not exist there."""
    wanted = f"no such mode {custom_mode}"
    texts = vehicle.status_texts(backlog=True)
    deadline = time.monotonic() + wait_s
    try:
        while (left_s := deadline - time.monotonic()) > 0:
            try:
                text = await asyncio.wait_for(anext(texts), left_s)
            except (TimeoutError, StopAsyncIteration):
                return False
            if text.strip().lower() == wanted:
                return True
        return False
    finally:
        await texts.aclose()


async def trigger(vehicle: Vehicle, req: ReturnRequest, autopilot_name: str = "",
                   on_sent: Callable[[], object] | None = None) -> str:
    """Send Return and confirm the mode. '' when engaged; else why the fallback should fly.
    `on_sent` runs once the command is on its way (SENT_HEAD_START_S after handing it to
    MAVSDK), beside the wait for its acknowledgement and the mode."""
    sending = asyncio.ensure_future(vehicle.return_to_launch())
    try:
        if on_sent is not None:
            await asyncio.wait({sending}, timeout=SENT_HEAD_START_S)
            on_sent()
        await sending
    except RefusedError as exc:
        result = getattr(exc, "result", "")
        family = autopilot_for(autopilot_name)
        number = family.return_custom_mode if family is not None else None
        if (result == "FAILED" and number is not None and req.fallback is not FallbackChoice.FORCE
                and await says_no_such_mode(vehicle, number, NO_SUCH_MODE_WAIT_S)):
            name = family.return_mode_name if family is not None else "Return"
            if req.fallback is FallbackChoice.AUTO:
                return f"the autopilot has no {name} (it said 'No such mode {number}')"
            raise RefusedError(
                f"{exc.message} The autopilot has no {name} ('No such mode {number}'); "
                "--fallback auto lets rtlctl fly it"
            ) from None
        if result == "UNSUPPORTED" and req.fallback is FallbackChoice.AUTO:
            return "the autopilot has no Return (UNSUPPORTED)"
        if req.fallback is FallbackChoice.NEVER and result == "UNSUPPORTED":
            raise RefusedError(
                f"{exc.message} The autopilot lacks Return; --fallback auto lets rtlctl fly it"
            ) from None
        raise
    snap = await confirm_return(vehicle)
    if snap is not None:
        return ""
    mode = vehicle.snapshot().flight_mode.value
    if req.fallback is FallbackChoice.AUTO:
        return f"Return was accepted but the mode stayed {mode} for {ENGAGE_WAIT_S:g} s"
    raise RefusedError(
        f"Return was accepted but the vehicle stayed in {mode} for {ENGAGE_WAIT_S:g} s (it did "
        "not engage); check its messages, or allow the offboard fallback with --fallback auto"
    )


async def wait_for_mode(
    vehicle: Vehicle, modes: frozenset[FlightMode], timeout_s: float
) -> Snapshot | None:
    """The first snapshot whose mode is one of `modes` within `timeout_s`, else None."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while True:
        snap = vehicle.snapshot()
        if snap.flight_mode in modes:
            return snap
        if loop.time() >= deadline:
            return None
        await asyncio.sleep(MODE_POLL_S)
