"""Reading what `plan` and `check` need from a connected vehicle — and nothing more.

This is the read-only side of the shell: identity (VehicleFacts), the parameters a plan reads,
whether Return is available, and the profile comparison of `rtlctl diff`. The one write,
`apply_profile`, goes through rtlctl.params' all-or-nothing upload and is only called for a
checklist step that says `apply: true`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from rtlctl.base.errors import RefusedError
from rtlctl.base.paramcodec import encoding_for
from rtlctl.base.snapshot import Snapshot, VtolState
from rtlctl.base.waypoints import Mission, RallyPoint
from rtlctl.core.autopilots import PX4, Autopilot, Command, autopilot_for, describe, require
from rtlctl.core.planning import VehicleFacts
from rtlctl.core.returnlogic import Airframe
from rtlctl.vehicle import Vehicle, VehicleInfo
from rtlctl.vehicle import stored as stored_reader
from rtlctl.vehicle.stored import StoredPlaces as StoredPlaces

if TYPE_CHECKING:
    from rtlctl.checklist.params_check import ParamRow
    from rtlctl.checklist.return_checks import ModeListing, ReturnSupport
    from rtlctl.vehicle.capabilities import AvailableMode

# The checklist and the parameter layer are imported where they are used: `return` reads its
# facts through this module before the trigger and must not pay for them (issue 17).

_AIRFRAMES = {"mc": Airframe.MC, "fw": Airframe.FW, "vtol": Airframe.VTOL}
MODES_TIMEOUT_S = 3.0  # PX4 answers in one round trip; the rest is for lost answers


def facts_from_info(info: VehicleInfo, snap: Snapshot | None = None) -> VehicleFacts:
    """`other` vehicle types are planned as multicopters (the most conservative descent)."""
    airframe = _AIRFRAMES.get(info.vehicle_type, Airframe.MC)
    in_fw = airframe is Airframe.VTOL and snap is not None and snap.vtol_state is VtolState.FW
    return VehicleFacts(
        autopilot=info.autopilot,
        flight_sw_version=info.flight_sw_version or 0,
        airframe=airframe,
        in_fixed_wing=in_fw,
    )


async def read_plan_params(
    vehicle: Vehicle, info: VehicleInfo, timeout_s: float, *, complete: bool = True
) -> dict[str, float]:
    """The plan's parameters as the vehicle holds them; names it lacks are simply absent.

    `complete=False` (`return`, after the trigger): only this airframe's names, one pipelined
    burst, and a name left unanswered counts as absent — never the whole list, which a name
    the vehicle lacks would otherwise cost (the dashboard waits for this read)."""
    from rtlctl.core.planning import names_for_airframe
    from rtlctl.params.batch import BatchParams
    from rtlctl.params.session import batch_for, read_current

    family = autopilot_for(info.autopilot)
    facts = facts_from_info(info)
    names = facts.plan_param_names
    with (batch_for(vehicle, family) if family is not None
          else BatchParams(vehicle, encoding=encoding_for(info.autopilot))) as batch:
        if complete:
            current, _missing = await read_current(batch, list(names), timeout_s)
        else:
            current = await batch.read(names_for_airframe(names, facts.airframe),
                                       patience_s=timeout_s)
    return {n: float(v.value) for n, v in current.items()}


def return_support(facts: VehicleFacts, plan_params: dict[str, float]) -> ReturnSupport:
    """Judged from identity and parameters only: nothing is sent that could change the vehicle.

    - A PX4 of known release that has RTL_RETURN_ALT has Return (every PX4 release ships it).
    - A PX4 without RTL_RETURN_ALT is a build without the navigator's Return.
    - Anything else: not known.
    Offboard: every PX4 release accepts Offboard setpoints (the fallback's transport).
    """
    from rtlctl.checklist.return_checks import ReturnSupport

    family = autopilot_for(facts.autopilot)
    if family is not None and family.return_param_names:
        offboard: bool | None = True
        offboard_basis = family.setpoints_basis
        have = [n for n in family.return_param_names if n in plan_params]
        name = family.firmware(facts.airframe.value)
        if not have:
            return ReturnSupport(
                False,
                f"the vehicle has no {family.return_param_names[0]}: a {name} build without "
                f"{family.return_mode_name}",
                offboard,
                offboard_basis,
            )
        if facts.release_text is not None:
            return ReturnSupport(
                True, f"{facts.label} with {have[0]}", offboard, offboard_basis
            )
        return ReturnSupport(None, f"{name} of unknown release", offboard, offboard_basis)
    return ReturnSupport(
        None,
        f"{facts.autopilot} autopilot: rtlctl cannot tell without trying",
        None,
        f"{facts.autopilot} autopilot: not known",
    )


def mode_listing(modes: list[AvailableMode] | None, px4: bool) -> ModeListing | None:
    from rtlctl.checklist.return_checks import ModeListing
    from rtlctl.vehicle.capabilities import is_offboard, is_return

    if modes is None:
        return None
    return ModeListing(
        received=len(modes),
        number_modes=modes[0].number_modes if modes else 0,
        has_return=any(is_return(m, px4) for m in modes),
        has_offboard=any(is_offboard(m, px4) for m in modes),
    )


class VehicleProbe:
    """`checklist.runner.Probe` over one connected vehicle; caches what does not change."""

    def __init__(self, vehicle: Vehicle, info: VehicleInfo, timeout_s: float) -> None:
        self._vehicle = vehicle
        self._info = info
        self._timeout_s = timeout_s
        self._params: dict[str, float] | None = None
        self._stored: StoredPlaces | None = None

    def snapshot(self) -> Snapshot:
        return self._vehicle.snapshot()

    def _autopilot(self) -> Autopilot:
        return require(self._info, Command.CHECK)

    async def facts(self) -> VehicleFacts:
        return facts_from_info(self._info, self._vehicle.snapshot())

    async def plan_params(self) -> dict[str, float]:
        if self._params is None:
            self._params = await read_plan_params(self._vehicle, self._info, self._timeout_s)
        return self._params

    async def stored_places(self) -> tuple[tuple[RallyPoint, ...], Mission | None]:
        """The rally points and mission RTL_TYPE reads, downloaded once (read-only)."""
        if self._stored is None:
            from rtlctl.core.planning import rtl_type_of

            family = autopilot_for(self._info.autopilot)
            if family is None or family.destination_param is None:
                self._stored = StoredPlaces()
            else:
                self._stored = await read_stored_places(
                    self._vehicle, self._info.autopilot, self._timeout_s,
                    rtl_type=rtl_type_of(await self.plan_params()))
        return self._stored.rally_points, self._stored.mission

    async def return_support(self) -> ReturnSupport:
        """The autopilot's mode list first (read-only: REQUEST_MESSAGE), then the heuristic."""
        from rtlctl.checklist.return_checks import judge_return_support
        from rtlctl.vehicle.capabilities import available_modes

        heuristic = return_support(await self.facts(), await self.plan_params())
        modes = await available_modes(self._vehicle, min(self._timeout_s, MODES_TIMEOUT_S))
        return judge_return_support(
            mode_listing(modes, self._info.autopilot == "PX4"), heuristic
        )

    async def compare_profile(self, profile: Path) -> list[ParamRow]:
        """The `rtlctl diff` comparison, on this connection."""
        from rtlctl.checklist.params_check import ParamRow
        from rtlctl.params.formats import read_profile
        from rtlctl.params.session import (
            batch_for,
            diff_rows,
            profile_targets,
            read_current,
            resolve_for,
        )
        from rtlctl.params.validate import format_value

        autopilot = self._autopilot()
        settings, targets = profile_targets(read_profile(str(profile)), self._info, autopilot)
        with batch_for(self._vehicle, autopilot) as batch:
            current, _ = await read_current(batch, [t.name for t in targets], self._timeout_s)
        present, absent = resolve_for(autopilot, self._info, targets, settings, current)
        rows = diff_rows(present + [t for t in targets if t.name in absent], current)
        return [
            ParamRow(
                r.name,
                format_value(r.type, r.profile),
                None if r.vehicle is None else format_value(r.type, r.vehicle),
                r.status == "same",
            )
            for r in rows
        ]

    async def apply_profile(self, profile: Path) -> str:
        """set-params' all-or-nothing upload of the profile (no prompt: the checklist asked)."""
        from rtlctl.params.formats import read_profile
        from rtlctl.params.session import batch_for, profile_targets, read_current, resolve_for
        from rtlctl.params.upload import execute, make_plan

        autopilot = self._autopilot()
        settings, targets = profile_targets(read_profile(str(profile)), self._info, autopilot)
        label = os.path.basename(profile)
        with batch_for(self._vehicle, autopilot) as batch:
            current, _ = await read_current(batch, [t.name for t in targets], self._timeout_s)
            present, absent = resolve_for(autopilot, self._info, targets, settings, current)
            if absent and autopilot is not PX4:  # never "skipped" off PX4 (see set-params)
                raise RefusedError(f"applying {label} refused: {describe(self._info)} has no "
                                   f"{', '.join(absent)}; nothing was written")
            plan = make_plan(present + [t for t in targets if t.name in absent], current)
            report = await execute(plan, batch, patience_s=self._timeout_s)
        self._params = None  # the plan's parameters may have changed
        if not report.ok:
            raise RefusedError(f"applying {label} failed: {report.message}")
        return f"applied {label}: {report.message}"


async def read_stored_places(
    vehicle: Vehicle, autopilot: str, timeout_s: float, *, rtl_type: int | None = None,
    limit_s: float = 10.0,
) -> StoredPlaces:
    """The one reader of the stored destinations (`return`, `status`, `plan`, `check`): the
    family's destination parameter (PX4's RTL_TYPE) unless `rtl_type` is given, and the rally
    points and mission it implies (rtlctl.vehicle.stored: concurrent, counts first, cached by
    opaque id). An autopilot rtlctl does not know stores nothing it reads."""
    family = autopilot_for(autopilot)
    if family is None:
        return StoredPlaces()
    return await stored_reader.read_stored_places(
        vehicle, timeout_s, rtl_type=rtl_type, param=family.destination_param,
        encoding=encoding_for(autopilot), limit_s=limit_s)
