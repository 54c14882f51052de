"""Checks on rally points before anything is sent, and the comparison used to verify an upload.

PX4 stores whatever it is sent (a latitude of 91, a NaN altitude, a frame its Return cannot
read), so these checks are the only guard. Errors stop before connecting or before the upload
(exit 2); warnings name points PX4 will silently not use. Pure: no I/O.

Capacity: PX4 keeps rally points in dataman's DM_KEY_SAFE_POINTS, 32 entries on every build
except memory-constrained boards (8); PX4 answers a longer list with MAV_MISSION_NO_SPACE.
rtlctl refuses more than 32 up front and reports the vehicle's NO_SPACE as a refusal (exit 4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rtlctl.base.errors import UnsupportedAutopilotError, UsageError
from rtlctl.base.waypoints import Frame, RallyPoint
from rtlctl.core.px4_release import ReleaseQuirks, rally_readback_equal
from rtlctl.core.returnlogic import haversine_m, offset_deg
from rtlctl.rally.files import Home, PointSpec, read_rally_file

RALLY_CAPACITY = 32
NEAR_HOME_M = 10.0  # PX4 v1.14+: MAX_DIST_FROM_HOME_FOR_LAND_APPROACHES — such points are ignored
FAR_FROM_HOME_M = 50_000.0  # beyond this a point is almost certainly a typo (swapped lat/lon)
MAX_ABS_ALT_M = 10_000.0
LATLON_TOL_DEG = 1e-7 * 1.01  # one degE7 step (what MISSION_ITEM_INT can carry), plus float slack
ALT_TOL_M = 0.01  # MISSION_ITEM_INT.z is float32: exact to well under a centimetre below 10 km
WRITE_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT})


@dataclass(frozen=True)
class Resolved:
    points: tuple[RallyPoint, ...]
    origins: tuple[str, ...]  # where each point came from, for messages
    notes: tuple[str, ...]  # conversions worth telling (frame 6 written as 3, …)


def _finite(value: float | None, origin: str, key: str) -> float:
    if value is None or not math.isfinite(value):
        raise UsageError(f"{origin}: {key} {value} is not a finite number; give a real value")
    return value


def resolve_points(
    specs: Sequence[PointSpec], home: Home | None, capacity: int = RALLY_CAPACITY
) -> Resolved:
    """Check every value and turn the specs into the points to upload (frames 0 or 3 only)."""
    if len(specs) > capacity:
        raise UsageError(
            f"{len(specs)} rally points, but PX4 stores at most {capacity}; remove "
            f"{len(specs) - capacity} of them")
    needing = [s.origin for s in specs if s.needs_home]
    if needing and home is None:
        raise UsageError(
            f"{needing[0]}{' and others' if len(needing) > 1 else ''} is given as north_m/"
            "east_m/up_m from home, but the vehicle has no home position; wait for a GPS fix "
            "and home, or give lat_deg/lon_deg/alt_m instead")
    points, notes = [], []
    for s in specs:
        alt = _finite(s.alt_m, s.origin, "up_m" if s.needs_home else "alt_m")
        if abs(alt) > MAX_ABS_ALT_M:
            raise UsageError(f"{s.origin}: altitude {alt:g} m is beyond ±{MAX_ABS_ALT_M:g} m; "
                             "check the value and its frame (amsl or home)")
        if s.needs_home:
            assert home is not None
            north = _finite(s.north_m, s.origin, "north_m")
            east = _finite(s.east_m, s.origin, "east_m")
            if max(abs(north), abs(east)) > 2 * FAR_FROM_HOME_M:
                raise UsageError(f"{s.origin}: {max(abs(north), abs(east)):g} m from home is "
                                 "too far for a rally point; check north_m/east_m")
            lat, lon = offset_deg(home[0], home[1], north, east)
        else:
            lat = _finite(s.lat_deg, s.origin, "lat_deg")
            lon = _finite(s.lon_deg, s.origin, "lon_deg")
        if not -90.0 <= lat <= 90.0:
            raise UsageError(f"{s.origin}: latitude {lat:g} is outside −90..90°; check it "
                             "(lat and lon swapped?)")
        if not -180.0 <= lon <= 180.0:
            raise UsageError(f"{s.origin}: longitude {lon:g} is outside −180..180°; check it")
        if s.frame not in WRITE_FRAMES:  # files.py maps every accepted frame to 0 or 3
            raise UsageError(f"{s.origin}: frame {int(s.frame)} is not one rtlctl writes; use "
                             "'amsl' or 'home'")
        points.append(RallyPoint(lat, lon, alt, int(s.frame)))
        if s.note:
            notes.append(f"{s.origin}: {s.note}")
    return Resolved(tuple(points), tuple(s.origin for s in specs), tuple(notes))


def point_warnings(
    points: Sequence[RallyPoint], home: Home | None, release: tuple[int, int] | None,
    origins: Sequence[str] = (),
) -> list[str]:
    """Points PX4 will ignore (within 10 m of home, v1.14+) and points absurdly far away."""
    if home is None:
        return []
    out = []
    for i, p in enumerate(points):
        name = origins[i] if i < len(origins) else f"rally point {i + 1}"
        d = haversine_m(home[0], home[1], p.lat_deg, p.lon_deg)
        if d < NEAR_HOME_M and (release is None or release >= (1, 14)):
            out.append(f"{name} is {d:.1f} m from home: PX4 1.14+ ignores rally points within "
                       f"{NEAR_HOME_M:g} m of home (Return goes home instead)")
        elif d > FAR_FROM_HOME_M:
            out.append(f"{name} is {d / 1000:.1f} km from home: check its coordinates (lat and "
                       "lon swapped? another field?)")
        if p.frame in (Frame.GLOBAL, Frame.GLOBAL_INT) and abs(p.alt_m - home[2]) > 2000:
            out.append(f"{name}: altitude {p.alt_m:g} m AMSL is {p.alt_m - home[2]:+.0f} m from "
                       "home's; did you mean frame: home?")
    return out


def unsafe_frame_warnings(points: Sequence[RallyPoint],
                          quirks: ReleaseQuirks | None = None) -> list[str]:
    """Stored points PX4's Return cannot read (px4-reference.md §9: frame 6 → hover/fly away
    on ≤ 1.16; with `quirks` of a newer release, only frames that release cannot read)."""
    if quirks is not None:
        return [
            f"rally point {i + 1} is stored in frame {p.frame}, which {quirks.name}'s Return "
            "cannot use; rewrite it with `rtlctl rally get -o FILE.yaml` then "
            "`rtlctl rally set FILE.yaml`, which writes frame 0 or 3"
            for i, p in enumerate(points) if p.frame not in quirks.readable_rally_frames
        ]
    return [
        f"rally point {i + 1} is stored in frame {p.frame}, which PX4's Return cannot use (it "
        "hovers or flies elsewhere); rewrite it with `rtlctl rally get -o FILE.yaml` then "
        "`rtlctl rally set FILE.yaml`, which writes frame 0 or 3"
        for i, p in enumerate(points) if not p.return_safe
    ]


def mismatch(sent: Sequence[RallyPoint], stored: Sequence[RallyPoint],
             quirks: ReleaseQuirks | None = None) -> str | None:
    """Why `stored` is not what was sent (None when equal: lat/lon to 1e-7°, alt to 1 cm,
    frame exact, or with `quirks` of a PX4 that stores a relative flag, the frame it reports
    for the one sent: 3 → 6, 0 → 5)."""
    if len(sent) != len(stored):
        return f"the vehicle holds {len(stored)} rally point(s), {len(sent)} were sent"
    for i, (a, b) in enumerate(zip(sent, stored, strict=True)):
        same = int(a.frame) == int(b.frame) or (
            quirks is not None and rally_readback_equal(int(a.frame), int(b.frame), quirks))
        if not same:
            return f"rally point {i + 1}: frame {b.frame} stored, {a.frame} sent"
        if abs(a.lat_deg - b.lat_deg) > LATLON_TOL_DEG or abs(a.lon_deg - b.lon_deg) > (
                LATLON_TOL_DEG):
            return (f"rally point {i + 1}: stored at {b.lat_deg:.7f}, {b.lon_deg:.7f}, sent "
                    f"{a.lat_deg:.7f}, {a.lon_deg:.7f}")
        if not abs(a.alt_m - b.alt_m) <= ALT_TOL_M:
            return f"rally point {i + 1}: altitude {b.alt_m:g} m stored, {a.alt_m:g} m sent"
    return None


INT16_MAX_M = 32767  # AP_Rally's RallyLocation.alt is an int16 of metres


def check_whole_metres_above_home(points: Sequence[RallyPoint], origins: Sequence[str],
                                  firmware: str) -> None:
    """ArduCopter (AP_Rally) truncates a rally altitude to whole metres and, on the releases
    rtlctl knows, reads it above home only (MissionItemProtocol_Rally refuses frame 0 with
    UNSUPPORTED_FRAME): refuse what it would store differently, before anything is sent, rather
    than let the read-back find it. AMSL → exit 9 (cannot be done there); 25.4 m → exit 2."""
    for i, point in enumerate(points):
        name = origins[i] if i < len(origins) else f"rally point {i + 1}"
        if point.frame not in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT):
            raise UnsupportedAutopilotError(
                f"{name}: altitude above sea level (frame {int(point.frame)}) — {firmware} "
                "stores rally altitudes above home only (AP_Rally); nothing was sent — give it "
                "as alt_m above home (frame: home) or up_m")
        if abs(point.alt_m) > INT16_MAX_M:
            raise UsageError(
                f"{name}: {point.alt_m:g} m above home — {firmware} stores rally altitudes as "
                f"whole metres within ±{INT16_MAX_M} (AP_Rally); nothing was sent")
        if point.alt_m != round(point.alt_m):
            raise UsageError(
                f"{name}: {point.alt_m:g} m above home — {firmware} stores rally altitudes in "
                f"whole metres (AP_Rally truncates the rest); use {math.floor(point.alt_m):g} "
                f"or {math.ceil(point.alt_m):g}; nothing was sent")


def load_rally_points(path: str, home: Home | None) -> tuple[RallyPoint, ...]:
    """Read and validate a rally file into the points rtlctl would upload (frames 0/3).

    `home` resolves points given from home; None is fine when the file has only lat/lon points.
    Raises UsageError (exit 2) for every problem.
    """
    return resolve_points(read_rally_file(path).specs, home).points
