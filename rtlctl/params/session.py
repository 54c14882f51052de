"""The set-params / get-params / diff workflows against a connected vehicle.

Order matters and is the point of this module: everything that can be checked is checked before
the first PARAM_SET leaves (offline first, then against what the autopilot says it has), the
crew sees the change and agrees, and only then the all-or-nothing upload runs. The CLI only
parses options into a `SetRequest` and renders what comes back.
"""

from __future__ import annotations

import os
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rtlctl.base.errors import ExitCode, LinkLostError, RefusedError, RtlctlError, UsageError
from rtlctl.base.interrupts import interrupt_event
from rtlctl.base.paramcodec import C_CAST, PX4_BYTEWISE, ParamType
from rtlctl.base.selection import Selection
from rtlctl.core.autopilots import FAMILIES, PX4, Autopilot, Command, IntEncoding, describe, require
from rtlctl.core.autopilots.neutral import is_neutral, native_settings
from rtlctl.core.catalogue import (
    Release,
    known_names,
    spec_for,
)
from rtlctl.core.settings import Setting, Target
from rtlctl.params.batch import BatchParams
from rtlctl.params.formats import Profile, read_profile
from rtlctl.params.upload import (
    Plan,
    Result,
    UploadReport,
    WireValue,
    dry_run_report,
    execute_or_roll_back,
    make_plan,
)
from rtlctl.params.validate import (
    format_value,
    parse_number,
    resolve_against_vehicle,
    validate_offline,
    values_match,
)
from rtlctl.vehicle import Vehicle, VehicleInfo, connect

# Named options → neutral profile keys (translated per autopilot) or PX4's own names.
NAMED_OPTIONS: dict[str, str] = {
    "--return-alt": "return_alt_m",
    "--descend-alt": "descend_alt_m",
    "--land-delay": "land_delay_s",
    "--min-dist": "RTL_MIN_DIST",
    "--cone-angle": "RTL_CONE_ANG",
    "--loiter-radius": "NAV_LOITER_RAD",
    "--final-alt": "final_alt_m",
    "--climb-min": "climb_min_m",
    "--cone-slope": "cone_slope",
    "--rtl-speed": "speed_m_s",
}
RC_OVERRIDE = "COM_RC_OVERRIDE"


@dataclass
class SetRequest:
    profile_path: str | None = None
    named: dict[str, str | None] = field(default_factory=dict)  # option → value as typed
    rc_override: bool | None = None  # --rc-override / --no-rc-override: bit 0 of the bitmask
    sets: list[str] = field(default_factory=list)  # raw NAME=VALUE
    dry_run: bool = False
    strict: bool = False
    connect_url: str = ""
    timeout_s: float = 10.0
    selection: Selection | None = None  # --sysid (one vehicle); fleets: params.fleet


@dataclass
class Context:
    """What the workflow learnt, for rendering also when it fails."""

    settings: list[Setting] = field(default_factory=list)
    info: VehicleInfo | None = None
    plan: Plan | None = None
    warnings: list[str] = field(default_factory=list)
    stage: str = "checking"  # "writing" once the first PARAM_SET may leave, then "done"
    interrupted: bool = False  # a Ctrl-C came as the upload was already over
    result: Result | None = None  # how the upload ended, once it has

    def interrupted_message(self) -> str:
        """The one true line for a Ctrl-C outside the write (which rolls back on its own)."""
        if self.stage == "done" and self.result is Result.APPLIED:
            return ("interrupted (Ctrl-C) after the upload: the change was complete before the "
                    "interrupt (see `rtlctl get-params`)")
        if self.stage == "done":
            return (f"interrupted (Ctrl-C) after the upload had ended ({self.result}): its "
                    "report may be cut short — `rtlctl get-params` shows the values")
        return "interrupted (Ctrl-C): nothing was written"


def parse_set_option(raw: str) -> tuple[str, str]:
    name, sep, value = raw.partition("=")
    if not sep or not name.strip():
        raise UsageError(f"--set {raw!r}: expected NAME=VALUE, e.g. --set RTL_RETURN_ALT=40")
    return name.strip(), value.strip()


def collect_settings(req: SetRequest, profile: Profile | None,
                     autopilot: Autopilot | None = PX4, release: Release | None = None,
                     label: str = "") -> list[Setting]:
    """The file's settings, then the options, which replace the file's value for that name —
    both in `autopilot`'s own parameters (neutral keys translated; None: as written)."""
    family = autopilot.family if autopilot is not None else None

    def native(settings: list[Setting]) -> list[Setting]:
        if autopilot is None:
            return settings
        return native_settings(settings, autopilot, label or autopilot.family, release)

    merged: dict[str, Setting] = {}
    if profile is not None:
        for s in native(profile.raw_settings(family)):
            merged[s.name] = s
    from_options: dict[str, str] = {}

    def put(s: Setting) -> None:
        if s.name in from_options:
            raise UsageError(
                f"{s.origin}: {s.name} is also given by {from_options[s.name]}; give it once"
            )
        from_options[s.name] = s.origin
        merged[s.name] = s

    for option, name in NAMED_OPTIONS.items():
        value = req.named.get(option)
        if value is not None:
            put(native([Setting(name, value, option)])[0])
    for raw in req.sets:
        name, value = parse_set_option(raw)
        put(native([Setting(name, value, "--set")])[0])
    if req.rc_override is not None and RC_OVERRIDE in from_options:
        raise UsageError(
            f"--{'' if req.rc_override else 'no-'}rc-override: {RC_OVERRIDE} is also given by "
            f"{from_options[RC_OVERRIDE]}; give it once"
        )
    return list(merged.values())


def precheck_offline(settings: Sequence[Setting]) -> None:
    """Before connecting (the autopilot is not known yet): every number parses, and a name one
    family's catalogue knows is valid there — so bad input is exit 2 without a vehicle."""
    native: dict[str, list[Setting]] = {}
    for s in settings:
        if is_neutral(s.name):
            parse_number(s)
            continue
        owner = next((f for f in FAMILIES if f.catalogue.is_known(s.name)), PX4)
        native.setdefault(owner.family, []).append(s)
    for f in FAMILIES:
        if native.get(f.family):
            validate_offline(native[f.family], None, f.catalogue,
                             c_cast=f.encoding is IntEncoding.C_CAST)


def release_of(info: VehicleInfo | None) -> Release | None:
    if info is None or info.release is None:
        return None
    try:
        major, minor = info.release.split(".")[:2]
        return int(major), int(minor.split("-")[0])
    except ValueError:
        return None


async def read_current(
    batch: BatchParams, names: Sequence[str], patience_s: float
) -> tuple[dict[str, WireValue], list[str]]:
    """Current values by one pipelined read; a name that gets no answer is checked against the
    vehicle's full list (PX4 does not answer for names it lacks, and loss looks the same)."""
    current = await batch.read(names, patience_s=patience_s)
    unanswered = [n for n in names if n not in current]
    if not unanswered:
        return current, []
    try:
        everything = await batch.list_all()
    except RtlctlError:
        everything = {}
    if not everything:
        raise LinkLostError(
            f"no answer for {', '.join(unanswered)} and no parameter list from the vehicle "
            "within --timeout; nothing was written — check the link and retry"
        )
    missing = []
    for n in unanswered:
        if n in everything:
            current[n] = everything[n]
        else:
            missing.append(n)
    return current, missing


async def run_set_params(
    req: SetRequest,
    ctx: Context,
    confirm: Callable[[Plan, Context], Awaitable[bool]],
    vehicle: Vehicle | None = None,
) -> UploadReport:
    """Validate → connect → read → resolve → plan → confirm → upload. Raises RtlctlError for
    anything that stops before writing (nothing sent); returns the report otherwise.

    `vehicle`: an already connected vehicle to use (the demo, a checklist) — a second MAVSDK
    connection on the same port would silently take its packets (mavsdk4-notes.md pitfall 8).
    """
    profile = read_profile(req.profile_path) if req.profile_path else None
    if profile is not None:
        ctx.warnings.extend(profile.warnings)
    ctx.settings = collect_settings(req, profile, None)
    if not ctx.settings and req.rc_override is None:
        raise UsageError(
            "nothing to set: give a PROFILE file, a named option (e.g. --return-alt 40) or "
            "--set NAME=VALUE"
        )
    precheck_offline(ctx.settings)

    if vehicle is not None:
        return await _set_params_on(vehicle, req, ctx, confirm, profile)
    async with connect(req.connect_url, req.timeout_s, req.selection) as connected:
        return await _set_params_on(connected, req, ctx, confirm, profile)


def profile_targets(profile: Profile, info: VehicleInfo, autopilot: Autopilot
                    ) -> tuple[list[Setting], list[Target]]:
    """A profile's settings for this vehicle, in its own parameters, validated for it."""
    release = release_of(info)
    settings = native_settings(profile.raw_settings(autopilot.family), autopilot,
                               describe(info), release)
    targets = validate_offline(settings, release, autopilot.catalogue,
                               c_cast=autopilot.encoding is IntEncoding.C_CAST)
    return settings, targets


def resolve_for(autopilot: Autopilot, info: VehicleInfo, targets: Sequence[Target],
                settings: Sequence[Setting], current: Mapping[str, WireValue]
                ) -> tuple[list[Target], list[str]]:
    """`resolve_against_vehicle` in this autopilot's catalogue, encoding and widths."""
    return resolve_against_vehicle(
        targets, {s.name: s for s in settings}, {n: v.type for n, v in current.items()},
        release_of(info), autopilot.catalogue,
        c_cast=autopilot.encoding is IntEncoding.C_CAST,
        vehicle_bits={n: v.int_bits for n, v in current.items()})


def batch_for(vehicle: Vehicle, autopilot: Autopilot) -> BatchParams:
    """The pipelined transport in the vehicle's own integer encoding."""
    if autopilot.encoding is IntEncoding.C_CAST:
        return BatchParams(vehicle, encoding=C_CAST, sync_name="SYSID_THISMAV")
    return BatchParams(vehicle, encoding=PX4_BYTEWISE)


async def _set_params_on(
    vehicle: Vehicle,
    req: SetRequest,
    ctx: Context,
    confirm: Callable[[Plan, Context], Awaitable[bool]],
    profile: Profile | None,
) -> UploadReport:
    ctx.info = info = await vehicle.info()
    autopilot = require(info, Command.SET_PARAMS)
    cat = autopilot.catalogue
    c_cast = autopilot.encoding is IntEncoding.C_CAST
    label = describe(info)
    release = release_of(info)
    # Everything in this autopilot's own parameters, validated before the first read.
    ctx.settings = collect_settings(req, profile, autopilot, release, label)
    if req.rc_override is not None and autopilot.rc_override_param is None:
        raise UsageError(
            f"--rc-override sets PX4's COM_RC_OVERRIDE; {label} has no such parameter (on "
            "ArduCopter the pilot takes over by switching modes); nothing was sent"
        )
    targets = validate_offline(ctx.settings, release, cat, c_cast=c_cast)
    if profile is not None and profile.vehicle and info.vehicle_type != profile.vehicle:
        ctx.warnings.append(
            f"{os.path.basename(profile.path)} is for vehicle '{profile.vehicle}', this "
            f"vehicle is '{info.vehicle_type}'"
        )
    with batch_for(vehicle, autopilot) as batch:
        names = [t.name for t in targets]
        if req.rc_override is not None and RC_OVERRIDE not in names:
            names.append(RC_OVERRIDE)
        extra = [n for n in autopilot.warning_param_names
                 if n not in names]  # for the consistency warnings
        current, missing = await read_current(batch, [*names, *extra], req.timeout_s)
        missing = [m for m in missing if m in names]
        targets, rc_setting = _apply_rc_override(req, targets, current)
        by_name = {s.name: s for s in ctx.settings}
        if rc_setting is not None:
            by_name[RC_OVERRIDE] = rc_setting
        vehicle_types = {n: v.type for n, v in current.items()}
        present, absent = resolve_against_vehicle(
            targets, by_name, vehicle_types, release, cat, c_cast=c_cast,
            vehicle_bits={n: v.int_bits for n, v in current.items()})
        for name in absent:
            origin = by_name[name].origin
            if req.strict or not autopilot.skips_missing_params:
                # Off PX4 a missing parameter is never skipped: the field report's ArduCopter
                # was told "nothing was written" (exit 0) while its return altitude stayed.
                raise RefusedError(
                    f"{origin}: this autopilot ({label}) has no {name}; nothing was "
                    "written — remove it from the profile"
                    + (", or drop --strict to skip it" if autopilot.skips_missing_params else "")
                )
            ctx.warnings.append(
                f"{origin}: this autopilot ({label}) has no {name}; skipped "
                "(--strict makes this an error)"
            )
        plan = make_plan(present + [_absent_target(n, targets) for n in absent], current)
        ctx.plan = plan
        final = {n: v.value for n, v in current.items()}
        final.update({t.name: t.value for t in present})
        vtype = info.vehicle_type if info.vehicle_type != "other" else (
            profile.vehicle if profile is not None else None)
        ctx.warnings.extend(autopilot.profile_warnings(final, vtype, release))
        if req.dry_run:
            return dry_run_report(plan, ctx.warnings)
        if plan.writes and not await confirm(plan, ctx):
            raise RefusedError("cancelled at the confirmation; nothing was written")
        ctx.stage = "writing"
        with interrupt_event() as interrupted:
            report = await execute_or_roll_back(plan, batch, patience_s=req.timeout_s,
                                                interrupted=interrupted, warnings=ctx.warnings)
        ctx.stage, ctx.result = "done", report.result
        ctx.interrupted = interrupted.is_set() and report.result is not Result.INTERRUPTED
        return report


def _absent_target(name: str, targets: Sequence[Target]) -> Target:
    return next(t for t in targets if t.name == name)


def _apply_rc_override(
    req: SetRequest, targets: list[Target], current: Mapping[str, WireValue]
) -> tuple[list[Target], Setting | None]:
    """--rc-override sets bit 0 of COM_RC_OVERRIDE and keeps the other bits as they are."""
    if req.rc_override is None:
        return targets, None
    origin = "--rc-override" if req.rc_override else "--no-rc-override"
    cur = current.get(RC_OVERRIDE)
    base = int(cur.value) if cur is not None else 0
    value = base | 1 if req.rc_override else base & ~1
    setting = Setting(RC_OVERRIDE, str(value), origin)
    target = Target(RC_OVERRIDE, ParamType.INT32, value, origin, spec_for(RC_OVERRIDE))
    return [*targets, target], setting


# ---------------------------------------------------------------- get-params


@dataclass(frozen=True)
class ParamRow:
    name: str
    type: ParamType
    value: int | float
    unit: str
    default: int | float | None
    description: str
    int_bits: int = 32

    @property
    def type_name(self) -> str:
        return f"INT{self.int_bits}" if self.type is ParamType.INT32 else self.type.value

    def as_json(self) -> dict[str, Any]:
        conv: Callable[[float], int | float] = (
            int if self.type is ParamType.INT32 else (lambda x: float(format_value(self.type, x)))
        )
        return {
            "name": self.name,
            "type": self.type_name,
            "value": conv(self.value),
            "unit": self.unit,
            "default": None if self.default is None else conv(self.default),
            "description": self.description,
        }


async def run_get_params(
    connect_url: str, timeout_s: float, all_params: bool, selection: Selection | None = None
) -> tuple[VehicleInfo, list[ParamRow], list[str]]:
    async with connect(connect_url, timeout_s, selection) as vehicle:
        info = await vehicle.info()
        autopilot = require(info, Command.GET_PARAMS)
        cat = autopilot.catalogue
        release = release_of(info)
        with batch_for(vehicle, autopilot) as batch:
            if all_params:
                values = await batch.list_all()
                names = sorted(values)
                missing: list[str] = []
            else:
                names = list(cat.return_related_names(release))
                values, missing = await read_current(batch, names, timeout_s)
    rows = []
    for n in names:
        if n not in values:
            continue
        v = values[n]
        spec = cat.spec_for(n, release)
        bits = spec.int_bits if spec is not None else v.int_bits
        rows.append(ParamRow(n, v.type, v.value, spec.unit if spec else "",
                             spec.default if spec else None, spec.description if spec else "",
                             bits))
    return info, rows, missing


# ---------------------------------------------------------------- diff


@dataclass(frozen=True)
class DiffRow:
    name: str
    type: ParamType | None
    unit: str
    vehicle: int | float | None  # None: the vehicle does not have it
    profile: int | float
    status: str  # "same" | "differs" | "missing"

    def as_json(self) -> dict[str, Any]:
        def conv(x: float | None) -> int | float | None:
            if x is None:
                return None
            return int(x) if self.type is ParamType.INT32 else float(format_value(self.type, x))

        return {"name": self.name, "type": None if self.type is None else self.type.value,
                "unit": self.unit, "vehicle": conv(self.vehicle), "profile": conv(self.profile),
                "status": self.status}


def diff_rows(targets: Sequence[Target], current: Mapping[str, WireValue]) -> list[DiffRow]:
    """Pure: compare validated profile values with the vehicle's (same tolerances as verify)."""
    rows = []
    for t in targets:
        cur = current.get(t.name)
        unit = t.spec.unit if t.spec else ""
        if cur is None:
            rows.append(DiffRow(t.name, t.type, unit, None, t.value, "missing"))
            continue
        same = values_match(cur.type, cur.value, t.value)
        rows.append(DiffRow(t.name, cur.type, unit, cur.value, t.value,
                            "same" if same else "differs"))
    return rows


async def run_diff(
    profile_path: str, connect_url: str, timeout_s: float, selection: Selection | None = None
) -> tuple[VehicleInfo, list[DiffRow], list[str]]:
    profile = read_profile(profile_path)
    precheck_offline(profile.raw_settings(None))
    async with connect(connect_url, timeout_s, selection) as vehicle:
        return await diff_on(vehicle, profile, timeout_s)


async def diff_on(
    vehicle: Vehicle, profile: Profile, timeout_s: float
) -> tuple[VehicleInfo, list[DiffRow], list[str]]:
    """The diff against one connected vehicle (`diff --all` runs it on each)."""
    warnings = list(profile.warnings)
    info = await vehicle.info()
    autopilot = require(info, Command.DIFF)
    settings, targets = profile_targets(profile, info, autopilot)
    with batch_for(vehicle, autopilot) as batch:
        current, _ = await read_current(batch, [t.name for t in targets], timeout_s)
    by_name = {s.name: s for s in settings}
    present, absent = resolve_for(autopilot, info, targets, settings, current)
    for name in absent:
        warnings.append(f"{by_name[name].origin}: this autopilot ({describe(info)}) has no "
                        f"{name}")
    rows = diff_rows(present + [t for t in targets if t.name in absent], current)
    return info, rows, warnings


def exit_code_for_diff(rows: Sequence[DiffRow]) -> ExitCode:
    return ExitCode.DIFFERS if any(r.status == "differs" for r in rows) else ExitCode.OK


__all__ = [
    "NAMED_OPTIONS",
    "Context",
    "DiffRow",
    "ParamRow",
    "SetRequest",
    "collect_settings",
    "diff_rows",
    "known_names",
    "run_diff",
    "run_get_params",
    "run_set_params",
]
