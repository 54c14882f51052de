"""What rtlctl knows about each PX4 release's Return beyond the altitude rule: the quirks it may
refuse on, and which of them were seen on which release (px4-reference.md §9–§10).

Release facts, not extrapolation. The frame-6 failure of §9 belongs to PX4 ≤ 1.16, whose safe
points kept the frame they were uploaded in (rtl.cpp reads frames 0 and 3 only). From the
navigator's mission_route_cache (commit 62c644465b, 2026-06, first in the 1.18 line) rally
points are stored with `altitude_is_relative`: a frame-3 upload is downloaded as frame 6, a
frame-0 upload as frame 5, and Return uses them correctly (measured on main bb59c637cd,
reporting 1.18.0). For a release rtlctl has no reference for (newer than the newest it knows,
or one between two it knows) it says the rule is unverified, applies the nearest known rule and
refuses nothing on a quirk that was not seen there: a refusal in an emergency must rest on a
measured fact. No I/O.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from rtlctl.base.waypoints import Frame

Release = tuple[int, int]

# The releases px4-reference.md describes (read at the tags, and 1.16 / main-after-1.18 flown).
KNOWN_RELEASES: tuple[Release, ...] = ((1, 11), (1, 12), (1, 13), (1, 14), (1, 15), (1, 16),
                                       (1, 18))
NEWEST_KNOWN: Release = KNOWN_RELEASES[-1]
OLDEST_KNOWN: Release = KNOWN_RELEASES[0]
# The last release whose safe points keep their uploaded frame (Return reads frames 0 and 3).
FRAME_KEPT_UP_TO: Release = (1, 16)
ROUTE_CACHE_COMMIT = "62c644465b"

_LEGACY_FRAMES = frozenset({int(Frame.GLOBAL), int(Frame.GLOBAL_RELATIVE_ALT)})
_ROUTE_CACHE_FRAMES = frozenset({int(Frame.GLOBAL), int(Frame.GLOBAL_RELATIVE_ALT),
                                 int(Frame.GLOBAL_INT), int(Frame.GLOBAL_RELATIVE_ALT_INT)})

RTL_TYPES_1_14: Mapping[int, str] = {
    0: "closest of home and rally points",
    1: "closest of mission landing and rally points; home only when neither exists",
    2: "mission landing via the mission path, else home via the reverse mission path",
    3: "closest of home, mission landing and rally points",
}
RTL_TYPES_1_15: Mapping[int, str] = {
    **RTL_TYPES_1_14,
    4: "mission landing or home via the reverse mission path, whichever takes fewer waypoints",
}
RTL_TYPES_1_18: Mapping[int, str] = {
    0: "closest of home and rally points, direct",
    1: "closest safe point other than home (mission landing or rally point), else home",
    2: "planned mission landing via the mission path, else home via the reverse mission",
    3: "closest of home, mission-landing start and rally points, direct",
    4: "mission landing or reverse mission to home, whichever is closer by mission indices",
    5: "directly to the closest rally point, ignoring mission landing and home",
}


@dataclass(frozen=True)
class ReleaseQuirks:
    """The destination facts of one PX4 release, and how sure rtlctl is of them."""

    release: Release | None  # None: the vehicle did not say
    verified: bool  # a release rtlctl has a reference for
    readable_rally_frames: frozenset[int]  # frames Return reads a rally point in
    frames_kept: bool  # a rally point's frame is stored as uploaded (≤ 1.16)
    no_mission_hovers: bool  # RTL_TYPE 2/4 without a mission hovers in place (measured 1.16)
    rtl_types: Mapping[int, str]
    basis: str  # which rule rtlctl applies and why, as a phrase
    # Only a quirk seen on this release (or on the ones its code matches, or the worst case of
    # an unreported release) may refuse Return.
    refuses_on_quirks: bool = True

    @property
    def rtl_type_range(self) -> str:
        values = sorted(self.rtl_types)
        return f"{values[0]}–{values[-1]}"

    def knows_rtl_type(self, value: int) -> bool:
        return value in self.rtl_types

    def unknown_rtl_type(self, value: int) -> str:
        """One phrase naming an RTL_TYPE this release's reference does not have."""
        return (f"RTL_TYPE {value} is not a value rtlctl knows for {self.name} "
                f"({self.rtl_type_range}); rtlctl does not guess where Return goes")

    @property
    def name(self) -> str:
        return "PX4 of unknown release" if self.release is None else (
            f"PX4 {self.release[0]}.{self.release[1]}")


def _rtl_types(release: Release) -> Mapping[int, str]:
    if release >= (1, 17):
        return RTL_TYPES_1_18
    return RTL_TYPES_1_15 if release >= (1, 15) else RTL_TYPES_1_14


def px4_quirks(release: Release | None) -> ReleaseQuirks:
    """The quirks of `release` (major, minor); None: not reported (the ≤ 1.16 worst case)."""
    if release is None:
        return ReleaseQuirks(None, False, _LEGACY_FRAMES, True, True, RTL_TYPES_1_15,
                             "release unknown: the PX4 1.16 facts (the worst case rtlctl knows)",
                             True)
    release = (release[0], release[1])
    verified = release in KNOWN_RELEASES
    label = f"PX4 {release[0]}.{release[1]}"
    if release > NEWEST_KNOWN:
        newest = f"{NEWEST_KNOWN[0]}.{NEWEST_KNOWN[1]}"
        return ReleaseQuirks(
            release, False, _ROUTE_CACHE_FRAMES, False, False, RTL_TYPES_1_18,
            f"{label} is newer than any release rtlctl knows (newest {newest}): the {newest} "
            "rule applies, unverified for it, and no quirk refuses Return", False)
    kept = release <= FRAME_KEPT_UP_TO
    frames = _LEGACY_FRAMES if kept else _ROUTE_CACHE_FRAMES
    if verified:
        basis = f"{label}: px4-reference facts"
    elif release < OLDEST_KNOWN:
        basis = (f"{label} is older than any release rtlctl knows: the {OLDEST_KNOWN[0]}."
                 f"{OLDEST_KNOWN[1]} facts apply, unverified for it")
    else:
        basis = (f"{label} has no reference in rtlctl (between known releases): the nearest "
                 "known facts apply, unverified for it, and no quirk refuses Return")
    # Older releases share ≤ 1.16's code (frames kept); a release between known ones does not
    # refuse on what was never seen on it.
    # From the route cache on, no quirk of §9 was seen to fail: nothing refuses there.
    refuses = (verified or release < OLDEST_KNOWN) and kept
    return ReleaseQuirks(release, verified, frames, kept, refuses, _rtl_types(release), basis,
                         refuses)


def rally_readback_equal(sent_frame: int, stored_frame: int, quirks: ReleaseQuirks) -> bool:
    """Whether a rally point sent in `sent_frame` reads back as itself: always when the frames
    match; on a release that stores `altitude_is_relative` also 3 → 6 (the same altitude
    reference) and 0 → 5 (AMSL)."""
    if sent_frame == stored_frame:
        return True
    if quirks.frames_kept and quirks.release is not None:
        return False
    return (sent_frame, stored_frame) in _SAME_REFERENCE


_SAME_REFERENCE = frozenset({(int(Frame.GLOBAL_RELATIVE_ALT), int(Frame.GLOBAL_RELATIVE_ALT_INT)),
                             (int(Frame.GLOBAL), int(Frame.GLOBAL_INT))})
