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

from rtlctl.errors import ExitCode, LinkLostError, RefusedError, RtlctlError, UsageError
from rtlctl.paramcodec import ParamType, encoding_for
from rtlctl.params.batch import BatchParams
from rtlctl.params.catalogue import (
    Release,
    known_names,
    release_text,
    return_related_names,
    spec_for,
)
from rtlctl.params.formats import Profile, read_profile
from rtlctl.params.upload import (
    Plan,
    UploadReport,
    WireValue,
    dry_run_report,
    execute,
    make_plan,
)
from rtlctl.params.validate import (
    Setting,
    Target,
    consistency_warnings,
    format_value,
    resolve_against_vehicle,
    validate_offline,
    values_match,
)
from rtlctl.vehicle import Vehicle, VehicleInfo, connect

# Named options → PX4 names (the seed page's seven).
NAMED_OPTIONS: dict[str, str] = {
    "--return-alt": "RTL_RETURN_ALT",
    "--descend-alt": "RTL_DESCEND_ALT",
    "--land-delay": "RTL_LAND_DELAY",
    "--min-dist": "RTL_MIN_DIST",
    "--cone-angle": "RTL_CONE_ANG",
    "--loiter-radius": "NAV_LOITER_RAD",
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


@dataclass
class Context:
    """What the workflow learnt, for rendering also when it fails."""

    settings: list[Setting] = field(default_factory=list)
    info: VehicleInfo | None = None
    plan: Plan | None = None
    warnings: list[str] = field(default_factory=list)


def parse_set_option(raw: str) -> tuple[str, str]:
    name, sep, value = raw.partition("=")
    if not sep or not name.strip():
        raise UsageError(f"--set {raw!r}: expected NAME=VALUE, e.g. --set RTL_RETURN_ALT=40")
    return name.strip(), value.strip()


def collect_settings(req: SetRequest, profile: Profile | None) -> list[Setting]:
    """The file's settings, then the options, which replace the file's value for that name."""
    merged: dict[str, Setting] = {}
    if profile is not None:
        for s in profile.settings():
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
            put(Setting(name, value, option))
    for raw in req.sets:
        name, value = parse_set_option(raw)
        put(Setting(name, value, "--set"))
    if req.rc_override is not None and RC_OVERRIDE in from_options:
        raise UsageError(
            f"--{'' if req.rc_override else 'no-'}rc-override: {RC_OVERRIDE} is also given by "
            f"{from_options[RC_OVERRIDE]}; give it once"
        )
    return list(merged.values())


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
    ctx.settings = collect_settings(req, profile)
    if not ctx.settings and req.rc_override is None:
        raise UsageError(
            "nothing to set: give a PROFILE file, a named option (e.g. --return-alt 40) or "
            "--set NAME=VALUE"
        )
    targets = validate_offline(ctx.settings)

    if vehicle is not None:
        return await _set_params_on(vehicle, req, ctx, confirm, profile, targets)
    async with connect(req.connect_url, req.timeout_s) as connected:
        return await _set_params_on(connected, req, ctx, confirm, profile, targets)


async def _set_params_on(
    vehicle: Vehicle,
    req: SetRequest,
    ctx: Context,
    confirm: Callable[[Plan, Context], Awaitable[bool]],
    profile: Profile | None,
    targets: list[Target],
) -> UploadReport:
    ctx.info = info = await vehicle.info(exact_type=False)  # no 1 s heartbeat wait
    release = release_of(info)
    if profile is not None and profile.vehicle and info.vehicle_type != profile.vehicle:
        ctx.warnings.append(
            f"{os.path.basename(profile.path)} is for vehicle '{profile.vehicle}', this "
            f"vehicle is '{info.vehicle_type}'"
        )
    with BatchParams(vehicle, encoding=encoding_for(info.autopilot)) as batch:
        names = [t.name for t in targets]
        if req.rc_override is not None and RC_OVERRIDE not in names:
            names.append(RC_OVERRIDE)
        extra = [n for n in ("RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY")
                 if n not in names]  # for the consistency warnings
        current, missing = await read_current(batch, [*names, *extra], req.timeout_s)
        missing = [m for m in missing if m in names]
        targets, rc_setting = _apply_rc_override(req, targets, current)
        by_name = {s.name: s for s in ctx.settings}
        if rc_setting is not None:
            by_name[RC_OVERRIDE] = rc_setting
        vehicle_types = {n: v.type for n, v in current.items()}
        present, absent = resolve_against_vehicle(targets, by_name, vehicle_types, release)
        rel_text = release_text(release) if release else "unknown release"
        for name in absent:
            origin = by_name[name].origin
            if req.strict:
                raise RefusedError(
                    f"{origin}: this autopilot (PX4 {rel_text}) has no {name}; nothing was "
                    "written — remove it from the profile, or drop --strict to skip it"
                )
            ctx.warnings.append(
                f"{origin}: this autopilot (PX4 {rel_text}) has no {name}; skipped "
                "(--strict makes this an error)"
            )
        plan = make_plan(present + [_absent_target(n, targets) for n in absent], current)
        ctx.plan = plan
        final = {n: v.value for n, v in current.items()}
        final.update({t.name: t.value for t in present})
        vtype = info.vehicle_type if info.vehicle_type != "other" else (
            profile.vehicle if profile is not None else None)
        ctx.warnings.extend(consistency_warnings(final, vtype, release))
        if req.dry_run:
            return dry_run_report(plan, ctx.warnings)
        if plan.writes and not await confirm(plan, ctx):
            raise RefusedError("cancelled at the confirmation; nothing was written")
        return await execute(plan, batch, patience_s=req.timeout_s, warnings=ctx.warnings)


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

    def as_json(self) -> dict[str, Any]:
        conv: Callable[[float], int | float] = (
            int if self.type is ParamType.INT32 else (lambda x: float(format_value(self.type, x)))
        )
        return {
            "name": self.name,
            "type": self.type.value,
            "value": conv(self.value),
            "unit": self.unit,
            "default": None if self.default is None else conv(self.default),
            "description": self.description,
        }


async def run_get_params(
    connect_url: str, timeout_s: float, all_params: bool
) -> tuple[VehicleInfo, list[ParamRow], list[str]]:
    async with connect(connect_url, timeout_s) as vehicle:
        info = await vehicle.info(exact_type=False)
        release = release_of(info)
        with BatchParams(vehicle, encoding=encoding_for(info.autopilot)) as batch:
            if all_params:
                values = await batch.list_all()
                names = sorted(values)
                missing: list[str] = []
            else:
                names = list(return_related_names(release))
                values, missing = await read_current(batch, names, timeout_s)
    rows = []
    for n in names:
        if n not in values:
            continue
        v = values[n]
        spec = spec_for(n, release)
        rows.append(ParamRow(n, v.type, v.value, spec.unit if spec else "",
                             spec.default if spec else None, spec.description if spec else ""))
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
    profile_path: str, connect_url: str, timeout_s: float
) -> tuple[VehicleInfo, list[DiffRow], list[str]]:
    profile = read_profile(profile_path)
    settings = profile.settings()
    targets = validate_offline(settings)
    warnings = list(profile.warnings)
    async with connect(connect_url, timeout_s) as vehicle:
        info = await vehicle.info(exact_type=False)
        release = release_of(info)
        with BatchParams(vehicle, encoding=encoding_for(info.autopilot)) as batch:
            current, _ = await read_current(batch, [t.name for t in targets], timeout_s)
    by_name = {s.name: s for s in settings}
    present, absent = resolve_against_vehicle(
        targets, by_name, {n: v.type for n, v in current.items()}, release)
    for name in absent:
        warnings.append(f"{by_name[name].origin}: this autopilot has no {name}")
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
