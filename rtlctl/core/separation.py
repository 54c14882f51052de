"""Pure: a deconflicted "everyone come home" — which altitudes each vehicle returns and holds at.

PX4 sends every vehicle of a fleet to its home at the same RTL_RETURN_ALT and lets them all
descend at once. Homes a few metres apart make that a collision. The schedule gives each
vehicle its own level, at least `separation_m` from every other:

- the FLOWN return altitude is what is stacked, not RTL_RETURN_ALT: a candidate parameter set is
  checked with `returnlogic.return_altitude` under every rule the vehicle may fly by (its
  autopilot's, and the offboard fallback's when that differs), so the cone, RTL_MIN_DIST and
  v1.16's clamp cannot put two vehicles on one level behind the crew's back;
- no vehicle flies lower than it would with its own parameters (the crew chose those for the
  terrain): levels are handed out upwards from each vehicle's own return altitude, lowest
  first, vehicles already higher (or farther) getting the higher levels so that climbs in
  parallel never cross;
- over home each vehicle holds (RTL_LAND_DELAY −1) at a hold altitude above the return level of
  every vehicle below it, so that a vehicle arriving later never descends through one already
  holding; the lowest keeps the crew's RTL_DESCEND_ALT;
- they land one at a time, lowest first.

Parameter bounds are those of each vehicle's PX4 release (RTL_RETURN_ALT ≤ 150 m and
RTL_DESCEND_ALT 2–100 m up to v1.13). What cannot be met is reported in `problems`, never
silently flown; a vehicle that is not a PX4 (ArduCopter's RTL has other parameters) is named
there and left out of the slots.

No I/O: every input is an argument.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

from rtlctl.core.catalogue import Release, spec_for
from rtlctl.core.returnlogic import Airframe, ReturnParams, Rule, plan_return, return_altitude

HOLD_FOREVER_S = -1.0  # RTL_LAND_DELAY: hold over home until told to land
LEVEL_STEP_M = 0.1  # levels are multiples of this (PX4 stores float32: keep the values short)
TOLERANCE_M = 1e-3
_SEARCH_STEPS = 400  # how far up (in LEVEL_STEP_M) a level is looked for past a blocked one


@dataclass(frozen=True)
class Returner:
    """One vehicle as the schedule sees it: where it is, what it has set, which rules apply."""

    sysid: int
    distance_m: float  # horizontal, to its home
    altitude_m: float  # above its home
    params: ReturnParams  # as set on the vehicle now
    rules: tuple[Rule, ...]  # every rule it may fly by (autopilot's; the fallback's if different)
    airframe: Airframe = Airframe.MC
    fixed_wing_return: bool = False  # plane, or VTOL flying as one
    release: Release | None = None  # PX4 (major, minor) for the parameter bounds


@dataclass(frozen=True)
class Slot:
    """One vehicle's place in the stack."""

    sysid: int
    land_order: int  # 1 lands first
    own_return_alt_m: float  # what it would fly with its own parameters
    return_alt_m: float  # the flown return altitude (returnlogic, every rule agrees)
    hold_alt_m: float  # where it holds over home, the level it lands from
    params: ReturnParams  # the parameters that produce them
    changes: tuple[tuple[str, float], ...]  # (PX4 name, new value) to upload, in upload order

    @property
    def climb_m(self) -> float:
        """How much higher than with its own parameters it returns."""
        return self.return_alt_m - self.own_return_alt_m


@dataclass(frozen=True)
class Schedule:
    separation_m: float
    slots: tuple[Slot, ...]  # in landing order, lowest first
    problems: tuple[str, ...]  # what could not be met; empty when the stack holds

    @property
    def ok(self) -> bool:
        return not self.problems

    def slot(self, sysid: int) -> Slot:
        return next(s for s in self.slots if s.sysid == sysid)


# --------------------------------------------------------------------------- flown altitudes


def flown_return_alt_m(v: Returner, params: ReturnParams, rule: Rule) -> float:
    """The return altitude `rule` flies for `v` with `params` (returnlogic, nothing else)."""
    return return_altitude(
        v.distance_m, v.altitude_m, params, rule, fixed_wing=v.fixed_wing_return
    ).altitude_m


def flown_hold_alt_m(v: Returner, params: ReturnParams, rule: Rule) -> float:
    return plan_return(
        distance_m=v.distance_m,
        altitude_m=v.altitude_m,
        params=params,
        rule=rule,
        airframe=v.airframe,
        in_fixed_wing=v.fixed_wing_return,
    ).hold_alt_m


def _flies_at(v: Returner, params: ReturnParams, level_m: float) -> bool:
    return all(abs(flown_return_alt_m(v, params, r) - level_m) <= TOLERANCE_M for r in v.rules)


def own_return_alt_m(v: Returner) -> float:
    """The highest of what its rules fly with its own parameters: the floor of its level."""
    return max(flown_return_alt_m(v, v.params, r) for r in v.rules)


def params_for_level(v: Returner, level_m: float) -> ReturnParams | None:
    """Parameters under which every rule of `v` returns at `level_m`, or None.

    Its own parameters when they already do; else RTL_RETURN_ALT alone, where the cone allows;
    else with RTL_CONE_ANG 0 (no cone from v1.14; 1° before) for a vehicle inside RTL_MIN_DIST;
    else with RTL_DESCEND_ALT at the level (the seed page and v1.11 return at RTL_DESCEND_ALT
    inside RTL_MIN_DIST).
    """
    if level_m < 0:
        return None
    own = replace(v.params, land_delay_s=HOLD_FOREVER_S)
    base = replace(own, return_alt_m=level_m)
    variants = (
        own,  # what it has set already flies there: change nothing else
        base,
        replace(base, cone_angle_deg=0),
        replace(base, descend_alt_m=level_m),
        replace(base, cone_angle_deg=0, descend_alt_m=level_m),
    )
    for params in variants:
        if _flies_at(v, params, level_m):
            return params
    return None


# --------------------------------------------------------------------------- the stack


def _up(x: float) -> float:
    """`x` rounded up to the level grid (with a hair of slack for float noise)."""
    return math.ceil(x / LEVEL_STEP_M - 1e-6) * LEVEL_STEP_M


def _clear_of(level: float, taken: Iterable[float], separation_m: float) -> bool:
    return all(abs(level - t) >= separation_m - TOLERANCE_M for t in taken)


def _bound(name: str, release: Release | None, field_: str) -> float | None:
    spec = spec_for(name, release)
    return None if spec is None else getattr(spec, field_)


def _find_level(
    v: Returner, floor_m: float, taken: Sequence[float], separation_m: float
) -> tuple[float, ReturnParams] | None:
    """The lowest level ≥ floor, clear of every taken one, that `v` can be made to fly."""
    candidates = sorted({_up(floor_m), *(_up(t + separation_m) for t in taken)})
    for start in (c for c in candidates if c >= floor_m - TOLERANCE_M):
        level = start
        for _ in range(_SEARCH_STEPS):
            if not _clear_of(level, taken, separation_m):
                break  # the next candidate covers what lies above this taken level
            params = params_for_level(v, level)
            if params is not None:
                return round(level, 3), params
            level = round(level + LEVEL_STEP_M, 3)
    return None


def _changes(before: ReturnParams, after: ReturnParams) -> tuple[tuple[str, float], ...]:
    out: list[tuple[str, float]] = []
    for name, attr in ReturnParams.PX4_NAMES.items():
        old, new = getattr(before, attr), getattr(after, attr)
        if old != new:
            out.append((name, float(new)))
    return tuple(out)


def stack(returners: Sequence[Returner], separation_m: float) -> Schedule:
    """Every vehicle's return and hold level, `separation_m` apart, and the landing order."""
    if not math.isfinite(separation_m) or separation_m <= 0:
        raise ValueError(f"separation must be a positive number of metres, not {separation_m!r}")
    problems: list[str] = []
    foreign = [v for v in returners if not all(r.is_px4 for r in v.rules)]
    for v in foreign:
        problems.append(
            f"vehicle {v.sysid} is not a PX4 (rule {', '.join(r.value for r in v.rules)}): the "
            "stack is computed for PX4's Return only; bring it home on its own first"
        )
    returners = [v for v in returners if v not in foreign]
    own = {v.sysid: own_return_alt_m(v) for v in returners}
    # Those no parameter can move fly their own altitude: placed first, the others fit around.
    pinned = [
        v for v in returners
        if params_for_level(v, _up(own[v.sysid] + 1.7 * separation_m)) is None
    ]
    pinned_ids = {v.sysid for v in pinned}
    free = sorted(
        (v for v in returners if v.sysid not in pinned_ids),
        key=lambda v: (own[v.sysid], v.altitude_m, v.distance_m, v.sysid),
    )
    levels: dict[int, tuple[float, ReturnParams]] = {}
    for v in pinned:
        level = own[v.sysid]
        spread = {round(flown_return_alt_m(v, v.params, r), 3) for r in v.rules}
        if len(spread) > 1:
            problems.append(
                f"vehicle {v.sysid}: its autopilot and the offboard fallback would return at "
                f"different altitudes ({', '.join(f'{a:g} m' for a in sorted(spread))}) and no "
                "parameter changes that; move it first"
            )
        if not _clear_of(level, (lv for lv, _ in levels.values()), separation_m):
            problems.append(
                f"vehicle {v.sysid} returns at {level:.1f} m whatever its parameters (it is "
                f"{v.distance_m:.0f} m from home at {v.altitude_m:.0f} m), within "
                f"{separation_m:g} m of another vehicle's level; move it first"
            )
        levels[v.sysid] = (level, replace(v.params, land_delay_s=HOLD_FOREVER_S))
    for v in free:
        found = _find_level(v, own[v.sysid], [lv for lv, _ in levels.values()], separation_m)
        if found is None:
            problems.append(f"vehicle {v.sysid}: no return level its rules would fly was found")
            levels[v.sysid] = (own[v.sysid], replace(v.params, land_delay_s=HOLD_FOREVER_S))
            continue
        levels[v.sysid] = found
    slots = _hold_levels(returners, levels, own, separation_m, problems)
    for slot in slots:
        v = next(r for r in returners if r.sysid == slot.sysid)
        _check_bounds(v, slot, problems)
    return Schedule(separation_m, slots, tuple(problems))


def _hold_levels(
    returners: Sequence[Returner],
    levels: dict[int, tuple[float, ReturnParams]],
    own: dict[int, float],
    separation_m: float,
    problems: list[str],
) -> tuple[Slot, ...]:
    """Hold altitudes in level order: above the return level of every vehicle below."""
    by_id = {v.sysid: v for v in returners}
    order = sorted(levels, key=lambda sid: (levels[sid][0], sid))
    slots: list[Slot] = []
    below_return: float | None = None
    for n, sid in enumerate(order, start=1):
        v = by_id[sid]
        level, params = levels[sid]
        wanted = min(params.descend_alt_m, level)
        if below_return is not None:
            wanted = max(wanted, _up(below_return + separation_m))
        wanted = min(wanted, level)
        held = replace(params, descend_alt_m=wanted)
        if not _flies_at(v, held, level):
            held = replace(params, descend_alt_m=level)  # RTL_DESCEND_ALT feeds the level
        hold = max(flown_hold_alt_m(v, held, r) for r in v.rules)
        if below_return is not None and hold < below_return + separation_m - TOLERANCE_M:
            problems.append(
                f"vehicle {sid} would hold at {hold:.1f} m, within {separation_m:g} m of the "
                f"return level {below_return:.1f} m below it"
            )
        slots.append(
            Slot(
                sysid=sid,
                land_order=n,
                own_return_alt_m=own[sid],
                return_alt_m=level,
                hold_alt_m=hold,
                params=held,
                changes=_changes(v.params, held),
            )
        )
        below_return = level
    return tuple(slots)


def _check_bounds(v: Returner, slot: Slot, problems: list[str]) -> None:
    """The release's parameter ranges: PX4 stores anything, so rtlctl must not send it."""
    for name, attr in (("RTL_RETURN_ALT", "return_alt_m"), ("RTL_DESCEND_ALT", "descend_alt_m")):
        value = getattr(slot.params, attr)
        high = _bound(name, v.release, "maximum")
        low = _bound(name, v.release, "minimum")
        if high is not None and value > high + TOLERANCE_M:
            problems.append(
                f"vehicle {v.sysid}: its level needs {name} {value:.1f} m, above this PX4 "
                f"release's maximum {high:g} m; use a smaller --separation or fewer vehicles"
            )
        if low is not None and value < low - TOLERANCE_M:
            problems.append(
                f"vehicle {v.sysid}: its level needs {name} {value:.1f} m, below this PX4 "
                f"release's minimum {low:g} m"
            )
