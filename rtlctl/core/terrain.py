"""Terrain under the planned return: how close the path comes to the ground, and what clears it.

PX4's Return (and ArduCopter's with RTL_ALT_TYPE 0) flies a straight line at an altitude above
its destination and knows nothing of the ridge in between. This module samples the planned
path — the corners `planning.profile_points` gives, between the vehicle and the destination —
every DEM pixel, asks an elevation sampler for the ground under each sample and reports the
least clearance, where it is, and the smallest return altitude that clears terrain + margin.
Vertical legs (the multicopter's climb over the start, the descent and landing at the
destination) are not sampled: they happen over ground the vehicle is already above, or over the
landing spot. No I/O: the sampler is handed in (rtlctl.base.dem reads the files).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from rtlctl.base.errors import UsageError
from rtlctl.base.snapshot import GeoPoint
from rtlctl.core.groundwatch import DEFAULT_MARGIN_M as DEFAULT_MARGIN_M
from rtlctl.core.groundwatch import GroundWatch as GroundWatch
from rtlctl.core.planning import PlanReport, profile_points
from rtlctl.core.returnlogic import EARTH_RADIUS_M, Airframe, Phase, haversine_m, ned_from

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

HOME_GROUND_TOLERANCE_M = 10.0  # home's altitude and the DEM's ground differ more: name it
PROFILE_POINTS = 400  # the ground profile kept for charts (highest ground per bucket)
NOISE_M = 1e-6  # below any DEM's resolution: float noise, not height


class Sampler(Protocol):
    """Ground heights, metres AMSL: NaN over a hole, `outside` where no file covers a point."""

    def heights_m(self, lats: Sequence[float] | FloatArray,
                  lons: Sequence[float] | FloatArray) -> tuple[FloatArray, BoolArray]: ...


@dataclass(frozen=True)
class PathSamples:
    """The planned path, one sample per DEM pixel, destination-relative."""

    lats: FloatArray
    lons: FloatArray
    to_destination_m: FloatArray  # horizontal distance left to the destination
    alt_m: FloatArray  # above the destination (above the ground, terrain-following)
    start_distance_m: float


def sample_path(
    corners: Sequence[tuple[float, float]], vehicle: GeoPoint, destination: GeoPoint,
    spacing_m: float,
) -> PathSamples:
    """Samples every `spacing_m` along the horizontal legs between `corners` (distance from the
    destination, altitude above it), on the straight line from the vehicle to the destination."""
    spacing = max(spacing_m, 0.05)
    d_parts: list[FloatArray] = []
    a_parts: list[FloatArray] = []
    for (d0, a0), (d1, a1) in itertools.pairwise(corners):
        if abs(d1 - d0) < 1e-6:
            continue
        n = math.ceil(abs(d1 - d0) / spacing) + 1
        f = np.linspace(0.0, 1.0, n)
        d_parts.append(d0 + (d1 - d0) * f)
        a_parts.append(a0 + (a1 - a0) * f)
    if not d_parts:
        d_parts, a_parts = [np.array([corners[0][0]])], [np.array([corners[0][1]])]
    dist = np.concatenate(d_parts)
    alt = np.concatenate(a_parts)
    start = max(corners[0][0], 1e-9)
    north, east = ned_from(destination.lat_deg, destination.lon_deg,
                           vehicle.lat_deg, vehicle.lon_deg)
    frac = dist / start
    lats = destination.lat_deg + np.degrees(north * frac / EARTH_RADIUS_M)
    lons = destination.lon_deg + np.degrees(
        east * frac / (EARTH_RADIUS_M * math.cos(math.radians(destination.lat_deg))))
    return PathSamples(lats, lons, dist, alt, corners[0][0])


@dataclass(frozen=True)
class TerrainReport:
    """What `plan`, `return` and `check` say about the ground under the return."""

    margin_m: float
    min_clearance_m: float
    at_distance_m: float  # from the destination
    from_home_m: float
    from_vehicle_m: float
    ground_amsl_m: float  # the ground where the clearance is least (the ridge)
    clears: bool
    suggested_return_alt_m: float  # above the destination; the smallest that clears + margin
    return_alt_m: float  # the plan's cruise altitude above the destination
    destination_amsl_m: float
    spacing_m: float
    samples: int
    unchecked_m: float  # path length over holes in the DEM (not checked)
    home_ground_amsl_m: float | None
    home_alt_amsl_m: float
    follows_terrain: bool = False
    profile: tuple[tuple[float, float], ...] = ()  # (to destination, ground above destination)
    # A fixed-wing's circle over the destination at RTL_DESCEND_ALT (None: no circle)
    loiter_clearance_m: float | None = None
    suggested_descend_alt_m: float | None = None

    @property
    def loiter_clears(self) -> bool:
        return self.loiter_clearance_m is None or self.loiter_clearance_m >= self.margin_m

    @property
    def home_mismatch_m(self) -> float | None:
        """How far home's altitude is from the DEM's ground there, when over the tolerance."""
        if self.home_ground_amsl_m is None:
            return None
        diff = self.home_alt_amsl_m - self.home_ground_amsl_m
        return diff if abs(diff) > HOME_GROUND_TOLERANCE_M else None

    @property
    def ridge_text(self) -> str:
        return (
            f"the ground {self.from_home_m:.0f} m from home ({self.from_vehicle_m:.0f} m from the "
            f"vehicle), {self.ground_amsl_m:.0f} m AMSL"
        )


def check_clearance(
    samples: PathSamples,
    sampler: Sampler,
    *,
    home: GeoPoint,
    destination_amsl_m: float,
    return_alt_m: float,
    margin_m: float,
    spacing_m: float,
    follows_terrain: bool = False,
) -> TerrainReport:
    """The least clearance along the samples, where, and the return altitude that clears.

    `follows_terrain`: the altitudes are above the ground under the vehicle (ArduCopter
    RTL_ALT_TYPE 1, the DEM standing in for its terrain database)."""
    lats = np.append(samples.lats, home.lat_deg)
    lons = np.append(samples.lons, home.lon_deg)
    ground_all, outside_all = sampler.heights_m(lats, lons)
    ground, outside = ground_all[:-1], outside_all[:-1]
    if outside.any():
        i = int(np.argmax(outside))
        raise UsageError(
            f"--terrain: the return path leaves the elevation model's cover "
            f"{samples.start_distance_m - samples.to_destination_m[i]:.0f} m from the vehicle "
            f"(at {samples.lats[i]:.6f}, {samples.lons[i]:.6f}); give a DEM (or more tiles) that "
            "covers the whole path from the vehicle to the destination"
        )
    valid = ~np.isnan(ground)
    if not valid.any():
        raise UsageError(
            "--terrain: the elevation model has no data under the return path (all nodata); "
            "give a DEM with heights along the path"
        )
    above = ground - destination_amsl_m  # ground above the destination
    clearance = samples.alt_m if follows_terrain else samples.alt_m - above
    clearance = np.where(valid, clearance, np.inf)
    i = int(np.argmin(clearance))
    need = margin_m + (0.0 if follows_terrain else float(np.max(above[valid])))
    home_ground = None if outside_all[-1] or math.isnan(ground_all[-1]) else float(ground_all[-1])
    d = float(samples.to_destination_m[i])
    return TerrainReport(
        margin_m=margin_m,
        min_clearance_m=float(clearance[i]),
        at_distance_m=d,
        from_home_m=haversine_m(home.lat_deg, home.lon_deg, float(samples.lats[i]),
                                float(samples.lons[i])),
        from_vehicle_m=max(0.0, samples.start_distance_m - d),
        ground_amsl_m=float(ground[i]),
        clears=float(clearance[i]) >= margin_m,
        suggested_return_alt_m=metres_up(need),
        return_alt_m=return_alt_m,
        destination_amsl_m=destination_amsl_m,
        spacing_m=spacing_m,
        samples=int(samples.lats.size),
        unchecked_m=float(np.count_nonzero(~valid)) * spacing_m,
        home_ground_amsl_m=home_ground,
        home_alt_amsl_m=home.alt_amsl_m,
        follows_terrain=follows_terrain,
        profile=_profile(samples.to_destination_m, np.where(valid, above, np.nan)),
    )


def _profile(dist: FloatArray, above: FloatArray) -> tuple[tuple[float, float], ...]:
    """The highest ground per bucket: a chart never hides a ridge between its columns."""
    n = dist.size
    if n > PROFILE_POINTS:
        edges = np.linspace(0, n, PROFILE_POINTS + 1).astype(np.int64)[:-1]
        filled = np.where(np.isnan(above), -np.inf, above)
        dist = np.add.reduceat(dist, edges) / np.diff(np.append(edges, n))
        above = np.maximum.reduceat(filled, edges)
    return tuple((float(x), float(y)) for x, y in zip(dist, above, strict=True)
                 if math.isfinite(y))


def shortfall_text(report: TerrainReport, setting: str) -> str:
    """Where the return comes too close to the ground, and the altitude that clears it
    (`setting`: that altitude as the parameter to set, `return_setting`)."""
    fix = (f"a return altitude of {report.margin_m:g} m above the ground clears it (set "
           f"{setting})" if report.follows_terrain else
           f"a return altitude of {report.suggested_return_alt_m:.0f} m clears it (set {setting})")
    if report.min_clearance_m >= report.margin_m and not report.loiter_clears:
        return loiter_text(report)
    return (
        f"the return clears terrain by {report.min_clearance_m:.1f} m, less than the "
        f"{report.margin_m:g} m margin, over {report.ridge_text}; {fix}"
    )


def refusal_text(report: TerrainReport, setting: str) -> str:
    """Why `return --terrain` refuses, what altitude clears, and how to send anyway."""
    return f"{shortfall_text(report, setting)}, or add --accept-terrain to send Return anyway"


def metres_up(need_m: float) -> float:
    """The whole metres that meet `need_m`. A DEM height minus the destination's altitude
    carries float noise (1.81 m comes back as 1.8100000000000023): a micrometre over a whole
    metre is that metre, not the next one."""
    return float(math.ceil(need_m - NOISE_M))


def suggested_setting(report: PlanReport, t: TerrainReport) -> str:
    return return_setting(report, t.margin_m if t.follows_terrain else t.suggested_return_alt_m)


def loiter_text(report: TerrainReport) -> str:
    assert report.loiter_clearance_m is not None
    return (
        f"the circle over the destination clears terrain by {report.loiter_clearance_m:.1f} m, "
        f"less than the {report.margin_m:g} m margin; RTL_DESCEND_ALT "
        f"{report.suggested_descend_alt_m:.0f} clears it"
    )


def terrain_notes(report: TerrainReport) -> list[str]:
    """The warnings that go with a terrain check (a wrong DEM or home, holes in the data)."""
    notes = []
    if not report.loiter_clears and report.min_clearance_m < report.margin_m:
        notes.append(loiter_text(report))
    mismatch = report.home_mismatch_m
    if mismatch is not None and report.home_ground_amsl_m is not None:
        notes.append(
            f"home's altitude ({report.home_alt_amsl_m:.1f} m AMSL) is {abs(mismatch):.1f} m "
            f"{'above' if mismatch > 0 else 'below'} the DEM's ground there "
            f"({report.home_ground_amsl_m:.1f} m): a wrong DEM (or vertical datum) or a wrong home"
        )
    if report.home_ground_amsl_m is None:
        notes.append("home is not over the DEM's data: its altitude could not be compared")
    if report.unchecked_m > 0:
        notes.append(
            f"the DEM has no data under {report.unchecked_m:.0f} m of the path (holes): "
            "those stretches were not checked"
        )
    return notes


def terrain_to_dict(report: TerrainReport) -> dict[str, object]:
    """The `"terrain"` object of `plan --json` and `check --json`."""
    return {
        "min_clearance_m": round(report.min_clearance_m, 2),
        "at_distance_m": round(report.at_distance_m, 1),
        "from_home_m": round(report.from_home_m, 1),
        "from_vehicle_m": round(report.from_vehicle_m, 1),
        "ground_amsl_m": round(report.ground_amsl_m, 2),
        "clears": report.clears,
        "margin_m": report.margin_m,
        "suggested_return_alt_m": report.suggested_return_alt_m,
        "return_alt_m": round(report.return_alt_m, 2),
        "follows_terrain": report.follows_terrain,
        "spacing_m": round(report.spacing_m, 3),
        "samples": report.samples,
        "unchecked_m": round(report.unchecked_m, 1),
        "home_ground_amsl_m": None if report.home_ground_amsl_m is None
        else round(report.home_ground_amsl_m, 2),
        "home_alt_amsl_m": round(report.home_alt_amsl_m, 2),
        "loiter_clearance_m": None if report.loiter_clearance_m is None
        else round(report.loiter_clearance_m, 2),
        "suggested_descend_alt_m": report.suggested_descend_alt_m,
        "notes": terrain_notes(report),
    }


def follows_terrain(report: PlanReport) -> bool:
    """ArduCopter with RTL_ALT_TYPE 1 holds its altitude above the terrain (the DEM stands in
    for its terrain database); every other rule flies an altitude above the destination."""
    alt_type = report.params.values.get("RTL_ALT_TYPE", 0.0)
    return not report.plan.rule.is_px4 and math.isfinite(alt_type) and round(alt_type) == 1


def return_setting(report: PlanReport, alt_m: float) -> str:
    """A return altitude as the parameter setting the autopilot takes, in its own unit."""
    if report.plan.rule.is_px4:
        return f"RTL_RETURN_ALT {alt_m:.0f}"
    if "RTL_ALT_M" in report.params.values:
        return f"RTL_ALT_M {alt_m:.0f}"
    return f"RTL_ALT {alt_m * 100:.0f} (cm)"


def plan_samples(report: PlanReport, spacing_m: float) -> PathSamples:
    """The samples of `report`'s planned path (to its destination), `spacing_m` apart."""
    places = report.places
    if places is None:
        raise UsageError(
            "--terrain needs to know where home is: add --home LAT,LON,ALT_AMSL to the offline "
            "plan (or use a .plan with a planned home position)"
        )
    plan = report.plan
    dest = plan.destination.point if plan.destination is not None else places.home
    return sample_path(profile_points(plan), places.vehicle, dest, spacing_m)


def loiter_samples(report: PlanReport, spacing_m: float) -> PathSamples | None:
    """A plane's circle over the destination at its hold altitude (PX4 descends and circles
    there at the loiter radius); None for every other return."""
    plan, places = report.plan, report.places
    if places is None or plan.airframe is not Airframe.FW or Phase.CIRCLING not in plan.phases:
        return None
    dest = plan.destination.point if plan.destination is not None else places.home
    radius = plan.params.loiter_radius_m
    n = max(16, math.ceil(2 * math.pi * radius / max(spacing_m, 0.05)))
    angle = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    lats = dest.lat_deg + np.degrees(radius * np.cos(angle) / EARTH_RADIUS_M)
    lons = dest.lon_deg + np.degrees(radius * np.sin(angle) / (
        EARTH_RADIUS_M * math.cos(math.radians(dest.lat_deg))))
    return PathSamples(lats, lons, np.full(n, radius), np.full(n, plan.hold_alt_m), radius)


def query_points(report: PlanReport, samples: PathSamples) -> tuple[FloatArray, FloatArray]:
    """What the sampler must cover: the path, a plane's circle and home (whose ground is
    compared)."""
    assert report.places is not None
    home = report.places.home
    circle = loiter_samples(report, 1.0)  # spacing: only its cover matters here
    lats, lons = samples.lats, samples.lons
    if circle is not None:
        lats, lons = np.append(lats, circle.lats), np.append(lons, circle.lons)
    return np.append(lats, home.lat_deg), np.append(lons, home.lon_deg)


def plan_clearance(
    report: PlanReport, samples: PathSamples, sampler: Sampler, margin_m: float,
    spacing_m: float,
) -> TerrainReport:
    """`check_clearance` for a plan: its destination, cruise altitude and altitude reference."""
    assert report.places is not None
    plan, home = report.plan, report.places.home
    dest = plan.destination.point if plan.destination is not None else home
    result = check_clearance(
        samples, sampler, home=home, destination_amsl_m=dest.alt_amsl_m,
        return_alt_m=plan.return_alt_m, margin_m=margin_m, spacing_m=spacing_m,
        follows_terrain=follows_terrain(report),
    )
    circle = loiter_samples(report, spacing_m)
    if circle is None:
        return result
    ground, _outside = sampler.heights_m(circle.lats, circle.lons)
    above = ground[~np.isnan(ground)] - dest.alt_amsl_m
    if above.size == 0:
        return result
    from dataclasses import replace

    low = float(plan.hold_alt_m - np.max(above))
    return replace(result, loiter_clearance_m=low, clears=result.clears and low >= margin_m,
                   suggested_descend_alt_m=metres_up(float(np.max(above)) + margin_m))


def in_terrain_frame(report: PlanReport, vehicle_ground_amsl_m: float | None) -> PlanReport:
    """RTL_ALT_TYPE 1: ArduCopter measures the start altitude above the terrain under the
    vehicle (its terrain database; the DEM here), not above home — the plan made again so."""
    places = report.places
    if not follows_terrain(report) or places is None or vehicle_ground_amsl_m is None:
        return report
    from dataclasses import replace

    from rtlctl.core.planning import build_report

    agl = places.vehicle.alt_amsl_m - vehicle_ground_amsl_m
    return build_report(
        start=replace(report.start, altitude_m=agl), facts=report.facts,
        airframe=report.plan.airframe, in_fixed_wing=False,
        vehicle_params=report.params.values, profile_params=None,
        rule_override=report.plan.rule, places=places,
    )
