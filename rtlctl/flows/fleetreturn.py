"""`return --all [--separation M]` and `watch --all`: connect the fleet, run the supervisor, and
for a deconflicted return stack, hold, land one at a time and restore.

The deconflicted return, in order (nothing is sent before step 3):
1. every vehicle's pre-checks (rtlctl.flows.fleetwatch) and one confirmation;
2. every vehicle's parameters and position → rtlctl.core.separation's stack; a stack that cannot be
   met refuses the command (exit 4) naming why;
3. the stacked RTL_RETURN_ALT / RTL_DESCEND_ALT (and RTL_CONE_ANG where the cone must go),
   RTL_LAND_DELAY −1, uploaded and read back on every vehicle (a value counts as written only
   when read back); a failure puts every vehicle back as it was and exits 4;
4. Return on every vehicle, watched to its hold over home (the configured end: exit 0 each);
5. Land on each vehicle in turn, lowest first, each once the one before has landed and
   disarmed;
6. every changed parameter restored and read back, on every vehicle.

Ctrl-C or a lost link part-way says which vehicles hold where, and restores what is safe as soon
as the link allows: a vehicle still in the air keeps RTL_LAND_DELAY −1 (restoring it would land
it through the vehicles below), everything else goes back.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
import time
from collections.abc import AsyncGenerator, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from rtlctl.base import stopsignals
from rtlctl.base.errors import ExitCode, RefusedError, RtlctlError
from rtlctl.base.interrupts import interrupt_event
from rtlctl.base.paramcodec import ParamType
from rtlctl.base.selection import Selection
from rtlctl.core.catalogue import spec_for
from rtlctl.core.monitor import distance_to
from rtlctl.core.separation import Returner, Schedule, stack
from rtlctl.flows.fleetwatch import VehicleResult, fleet_code, report, run_fleet
from rtlctl.flows.gather import facts_from_info
from rtlctl.flows.planreader import read_values
from rtlctl.flows.return_request import ReturnRequest
from rtlctl.flows.trigger import TELEMETRY_WAIT_S, plan_report, read_destinations
from rtlctl.params.validate import values_match

if TYPE_CHECKING:
    from rtlctl.vehicle import Vehicle
    from rtlctl.vehicle.fleet import Straggler

LAND_RATE_FLOOR_M_S = 0.3  # the slowest landing rtlctl waits for before calling it stuck
LAND_MARGIN_S = 60.0
RESTORE_RETRY_S = 1.0
# A fallback (offboard) vehicle holding over home with RTL_LAND_DELAY -1 would hold until
# Ctrl-C; after this long (vehicle clock) it is handed to the autopilot's Hold, counts as
# holding, and lands in its turn like the others.
FALLBACK_HOLD_S = 3.0


async def watch_fleet(req: ReturnRequest, selection: Selection) -> int:
    from rtlctl.vehicle import connect_fleet

    async with connect_fleet(req.connect_url, req.timeout_s, selection) as fleet:
        code, results = await run_fleet(req, list(fleet), attach=True)
    report(results, code, as_json=req.as_json)
    return int(code)


async def return_fleet(
    req: ReturnRequest,
    selection: Selection,
    *,
    skip_unready: bool = False,
    separation_m: float | None = None,
) -> int:
    from rtlctl.vehicle import connect_fleet

    async with connect_fleet(req.connect_url, req.timeout_s, selection) as fleet:
        return await return_vehicles(req, list(fleet), skip_unready=skip_unready,
                                     separation_m=separation_m)


async def return_vehicles(
    req: ReturnRequest,
    vehicles: list[Vehicle],
    *,
    skip_unready: bool = False,
    separation_m: float | None = None,
    stragglers: AsyncGenerator[Straggler, None] | None = None,
) -> int:
    """`return --all` on a connected fleet (the command line connects while this module loads);
    `stragglers`: those first heard after the choice (Fleet.stragglers, with --yes)."""
    if separation_m is None:
        code, results = await run_fleet(req, vehicles, skip_unready=skip_unready,
                                        stragglers=stragglers)
        report(results, code, as_json=req.as_json)
        return int(code)
    # The landings wait for every vehicle to hold: a deconflicted return is always watched.
    held = replace(req, watch=True, fallback_hold_s=FALLBACK_HOLD_S)
    return await _deconflicted(held, vehicles, separation_m, skip_unready)


# --------------------------------------------------------------------------- the stack


async def returner_of(vehicle: Vehicle, req: ReturnRequest) -> tuple[Returner, dict[str, float]]:
    """What the schedule needs from one vehicle (read-only), and every parameter it has."""
    info = await vehicle.info()
    await vehicle.wait_for_telemetry(min(req.timeout_s, TELEMETRY_WAIT_S))  # no-op when here
    snap = vehicle.snapshot()
    facts = facts_from_info(info, snap)
    stored, _rtl_type = await read_destinations(vehicle, facts, snap, req)
    values = await read_values(vehicle)
    rep = plan_report(snap, facts, values, req.rule, stored)
    rules = tuple(dict.fromkeys((rep.plan.rule, rep.fallback_plan.rule)))
    release = facts.release
    returner = Returner(
        sysid=vehicle.sysid,
        distance_m=rep.plan.distance_m,
        altitude_m=rep.plan.start_alt_m,
        params=rep.plan.params,
        rules=rules,
        airframe=rep.plan.airframe,
        fixed_wing_return=rep.plan.fixed_wing_return,
        release=None if release is None else (release[0], release[1]),
    )
    return returner, values


async def schedule_for(
    vehicles: Sequence[Vehicle], req: ReturnRequest, separation_m: float
) -> Schedule:
    read = await asyncio.gather(*(returner_of(v, req) for v in vehicles))
    return stack([r for r, _ in read], separation_m)


def schedule_lines(schedule: Schedule) -> list[str]:
    lines = [
        f"separation {schedule.separation_m:g} m: land order, return altitude flown, hold "
        "altitude, parameters to upload"
    ]
    for s in schedule.slots:
        changes = ", ".join(f"{n} {v:g}" for n, v in s.changes) or "none"
        climb = f" (+{s.climb_m:.1f} m over its own)" if s.climb_m > 0.05 else ""
        lines.append(
            f"  {s.land_order:>2}. sysid {s.sysid}: return at {s.return_alt_m:.1f} m{climb}, "
            f"hold at {s.hold_alt_m:.1f} m — {changes}"
        )
    lines += [f"  problem: {p}" for p in schedule.problems]
    return lines


def schedule_record(schedule: Schedule) -> dict[str, Any]:
    return {
        "separation_m": schedule.separation_m,
        "ok": schedule.ok,
        "problems": list(schedule.problems),
        "slots": [
            {"sysid": s.sysid, "land_order": s.land_order, "own_return_alt_m": s.own_return_alt_m,
             "return_alt_m": s.return_alt_m, "hold_alt_m": s.hold_alt_m,
             "changes": {n: v for n, v in s.changes}}
            for s in schedule.slots
        ],
    }


# --------------------------------------------------------------------------- parameters


def _type_of(name: str) -> ParamType:
    spec = spec_for(name)
    return spec.type if spec is not None else ParamType.FLOAT


@dataclass
class Changed:
    """What was written on one vehicle, with the value to put back."""

    sysid: int
    old: dict[str, float | int] = field(default_factory=dict)  # name → value before
    restored: set[str] = field(default_factory=set)


def _typed(name: str, value: float) -> float | int:
    return round(value) if _type_of(name) is ParamType.INT32 else float(value)


async def _write_verified(vehicle: Vehicle, values: dict[str, float | int]) -> list[str]:
    """Write and read back; the names that did not read back as written."""
    for name, value in values.items():
        with contextlib.suppress(RtlctlError):  # judged by the read-back below
            await vehicle.set_param(name, value, _type_of(name))
    read, _missing = await vehicle.read_params(tuple(values))
    return [
        n for n, v in values.items()
        if n not in read or not values_match(_type_of(n), read[n].value, v)
    ]


async def upload(vehicle: Vehicle, changes: Sequence[tuple[str, float]], record: Changed) -> None:
    names = tuple(n for n, _ in changes)
    before, missing = await vehicle.read_params(names)
    if missing:
        raise RefusedError(f"sysid {vehicle.sysid} lacks {', '.join(missing)}: cannot stack it")
    for name in names:
        record.old[name] = before[name].value
    wanted = {n: _typed(n, v) for n, v in changes}
    failed = await _write_verified(vehicle, wanted)
    if failed:
        raise RefusedError(
            f"sysid {vehicle.sysid} did not take {', '.join(failed)} (read back differently)"
        )


async def restore(
    vehicle: Vehicle,
    record: Changed,
    *,
    keep: frozenset[str] = frozenset(),
    timeout_s: float = 10.0,
) -> list[str]:
    """Put back what was changed (except `keep`), retrying while the link is down; the names
    still not restored."""
    deadline = time.monotonic() + timeout_s
    todo = {n: v for n, v in record.old.items() if n not in keep and n not in record.restored}
    while todo:
        try:
            failed = await _write_verified(vehicle, todo)
        except RtlctlError:
            failed = list(todo)
        record.restored |= set(todo) - set(failed)
        todo = {n: todo[n] for n in failed}
        if not todo or time.monotonic() >= deadline:
            break
        await asyncio.sleep(RESTORE_RETRY_S)
    return sorted(todo)


# --------------------------------------------------------------------------- the sequence


def _say(as_json: bool, text: str, **record: Any) -> None:
    if as_json:
        sys.stdout.write(json.dumps({**record, "text": text}, allow_nan=False) + "\n")
        sys.stdout.flush()
    else:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()


def where(vehicle: Vehicle) -> str:
    snap = vehicle.snapshot()
    alt = "?" if snap.alt_rel_m is None else f"{snap.alt_rel_m:.0f} m"
    dist = "?"
    if snap.position is not None and snap.home is not None:
        dist = f"{distance_to(snap.home, snap.position):.0f} m from home"
    state = "on the ground" if snap.on_ground else f"at {alt}, {dist}"
    return f"sysid {vehicle.sysid} {state} ({snap.flight_mode.value})"


async def land_in_turn(
    vehicles: dict[int, Vehicle], schedule: Schedule, stop: asyncio.Event, as_json: bool
) -> list[VehicleResult]:
    """Land the holding vehicles one at a time, lowest first, each once the one before has
    landed and disarmed."""
    results: list[VehicleResult] = []
    for slot in schedule.slots:
        vehicle = vehicles.get(slot.sysid)
        if vehicle is None:
            continue
        if stop.is_set():
            break
        _say(as_json, f"sysid {slot.sysid}: landing from {slot.hold_alt_m:.1f} m "
             f"({slot.land_order} of {len(schedule.slots)})", event="landing", sysid=slot.sysid)
        try:
            await vehicle.land()
        except RtlctlError as exc:
            results.append(VehicleResult(slot.sysid, exc.exit_code, exc.message))
            break
        deadline = time.monotonic() + slot.hold_alt_m / LAND_RATE_FLOOR_M_S + LAND_MARGIN_S
        while True:
            snap = vehicle.snapshot()
            if snap.on_ground and not snap.armed:
                dist = 0.0
                if snap.position is not None and snap.home is not None:
                    dist = distance_to(snap.home, snap.position)
                text = f"landed {dist:.1f} m from home and disarmed"
                _say(as_json, f"sysid {slot.sysid}: {text}", event="landed", sysid=slot.sysid)
                results.append(VehicleResult(slot.sysid, ExitCode.OK, text))
                break
            if stop.is_set():
                return results
            if time.monotonic() > deadline:
                results.append(VehicleResult(
                    slot.sysid, ExitCode.TIMEOUT,
                    f"did not land and disarm in time ({where(vehicle)}); the others hold"))
                return results
            await asyncio.sleep(0.2)
    return results


async def _deconflicted(
    req: ReturnRequest, vehicles: list[Vehicle], separation_m: float, skip_unready: bool
) -> int:
    by_id = {v.sysid: v for v in vehicles}
    records: dict[int, Changed] = {}
    schedule: Schedule | None = None

    async def prepare(chosen: Sequence[Vehicle]) -> None:
        nonlocal schedule
        schedule = await schedule_for(chosen, req, separation_m)
        if req.as_json:
            sys.stdout.write(json.dumps({"event": "schedule", **schedule_record(schedule)}) + "\n")
            sys.stdout.flush()
        else:
            for line in schedule_lines(schedule):
                _say(False, line)
        if not schedule.ok:
            raise RefusedError(
                "the altitude stack cannot be met, nothing was sent: "
                + "; ".join(schedule.problems)
            )

        async def one(slot_sysid: int) -> None:
            slot = schedule.slot(slot_sysid) if schedule else None
            assert slot is not None
            record = records.setdefault(slot_sysid, Changed(slot_sysid))
            await upload(by_id[slot_sysid], slot.changes, record)

        outcome = await asyncio.gather(*(one(s.sysid) for s in schedule.slots),
                                       return_exceptions=True)
        errors = [e for e in outcome if isinstance(e, BaseException)]
        if errors:
            await asyncio.gather(*(restore(by_id[s], r, timeout_s=req.timeout_s)
                                   for s, r in records.items()))
            first = errors[0]
            message = first.message if isinstance(first, RtlctlError) else repr(first)
            raise RefusedError(f"the altitude stack was not uploaded ({message}); every "
                               "vehicle's parameters were put back; nothing else was sent")
        _say(req.as_json, f"stack uploaded and read back on {len(records)} vehicles",
             event="uploaded")

    code = ExitCode.OK
    results: list[VehicleResult] = []
    with interrupt_event() as stop:
        try:
            code, results = await run_fleet(
                req, vehicles, skip_unready=skip_unready, before_trigger=prepare
            )
            if schedule is not None and code is ExitCode.OK and not stop.is_set():
                landed = await land_in_turn(by_id, schedule, stop, req.as_json)
                done = {r.sysid: r for r in landed}
                results = [done.get(r.sysid, r) for r in results]
                if stop.is_set():
                    results = [r if r.sysid in done else VehicleResult(
                        r.sysid, stopsignals.code(),
                        f"stopped ({stopsignals.name()}): {where(by_id[r.sysid])}")
                        for r in results]
                code = fleet_code(results)
        finally:
            await _restore_all(req, by_id, records)
    report(results, code, as_json=req.as_json)
    return int(code)


async def _restore_all(
    req: ReturnRequest, by_id: dict[int, Vehicle], records: dict[int, Changed]
) -> None:
    async def one(sysid: int, record: Changed) -> str:
        vehicle = by_id[sysid]
        snap = vehicle.snapshot()
        airborne = not snap.on_ground
        keep = frozenset({"RTL_LAND_DELAY"}) if airborne else frozenset()
        left = await restore(vehicle, record, keep=keep, timeout_s=req.timeout_s)
        parts = []
        if left:
            parts.append(f"NOT restored: {', '.join(left)} (link?) — check with `rtlctl diff`")
        if airborne and "RTL_LAND_DELAY" in record.old:
            parts.append(f"{where(vehicle)} keeps RTL_LAND_DELAY -1 so that it holds instead of "
                         "landing onto the others; land it, then set RTL_LAND_DELAY "
                         f"{record.old['RTL_LAND_DELAY']:g} again")
        head = f"sysid {sysid}: parameters restored"
        return head if not parts else head + "; " + "; ".join(parts)

    lines = await asyncio.gather(*(one(s, r) for s, r in records.items() if r.old))
    for line in lines:
        _say(req.as_json, line, event="restored", sysid=int(line.split()[1].rstrip(":")))
