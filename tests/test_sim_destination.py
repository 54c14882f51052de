"""The sim's Return flies to the destination PX4's rule picks (px4-reference.md §9).

In-process on the autopilot (fixed simulated steps, no sockets): the rally points and the
mission are put in the sim's store as the mission protocol would leave them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from rtlctl.base.waypoints import MavCmd, MissionItem, RallyPoint
from rtlctl.core.destination import DestinationKind, ReturnPath
from rtlctl.core.returnlogic import MC_ALT_ACCEPTANCE_M, Phase
from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.commands import Command, CommandHandler
from tests.sim_inprocess import in_process_px4

NAN = math.nan
MAV_CMD_DO_SET_MODE = 176
Sample = tuple[float, float, float, float, Phase]  # t, north, east, up above home, phase


def rally_at(
    ap: Autopilot, north_m: float, east_m: float, up_m: float = 0.0, frame: int = 3
) -> RallyPoint:
    lat, lon, alt = ap.to_global(ap.home.n + north_m, ap.home.e + east_m, ap.home.up + up_m)
    return RallyPoint(lat, lon, up_m if frame in (3, 6) else alt, frame)


def landing_items(ap: Autopilot, north_m: float, east_m: float) -> tuple[MissionItem, ...]:
    """Takeoff, a waypoint, DO_LAND_START, an approach 60 m south of the land item, the land."""

    def ll(n: float, e: float) -> tuple[float, float]:
        lat, lon, _ = ap.to_global(ap.home.n + n, ap.home.e + e, 0.0)
        return lat, lon

    return (
        MissionItem(0, MavCmd.NAV_TAKEOFF, 3, *ll(0, 0), 20.0),
        MissionItem(1, MavCmd.NAV_WAYPOINT, 3, *ll(200, 200), 40.0),
        MissionItem(2, MavCmd.DO_LAND_START, 2, 0.0, 0.0, 0.0),
        MissionItem(3, MavCmd.NAV_WAYPOINT, 3, *ll(north_m - 60, east_m), 20.0),
        MissionItem(4, MavCmd.NAV_LAND, 3, *ll(north_m, east_m), 0.0),
    )


def fly(
    ap: Autopilot, handler: CommandHandler, until: Callable[[Autopilot], bool],
    max_s: float = 600.0,
) -> list[Sample]:
    """Command Return, step until `until(ap)`; the track as (t, n, e, up above home, phase)."""
    assert handler.handle(Command(MAV_CMD_DO_SET_MODE, (1, 4, 5, NAN, NAN, NAN, NAN))) == 0
    track: list[Sample] = []
    t, dt = 0.0, 0.05
    while t < max_s:
        ap.step(dt)
        t += dt
        s = ap.model.state
        track.append((t, s.n - ap.home.n, s.e - ap.home.e, s.up - ap.home.up, ap.ret.phase))
        if until(ap):
            return track
    raise AssertionError(f"not done in {max_s} s: phase {ap.ret.phase}")


def landed(ap: Autopilot) -> bool:
    return ap.ret.phase is Phase.LANDED or (ap.landed and ap.ret.phase is Phase.LAND)


@pytest.mark.parametrize("release", ["1.11", "1.16"])
def test_mc_lands_at_the_closer_rally_point_at_the_planned_altitude(release: str) -> None:
    ap, handler, _store, _ = in_process_px4(
        "mc",
        release,
        (150.0, 0.0, 15.0),
        RTL_RETURN_ALT=30.0,
        RTL_CONE_ANG=0,
        RTL_LAND_DELAY=0.0,
    )
    ap.missions.set_rally((rally_at(ap, 0, 300), rally_at(ap, 90, 40, up_m=20.0)))
    track = fly(ap, handler, landed)
    dest, plan = ap.ret.px4_destination, ap.ret.plan
    assert dest is not None and plan is not None
    assert (dest.kind, dest.index) == (DestinationKind.RALLY, 1)
    acc = float(ap.params.get("NAV_ACC_RAD"))
    _, n, e, _, _ = track[-1]
    assert math.hypot(n - 90, e - 40) <= acc + 1.0
    cruise = [up for *_, up, ph in track if ph is Phase.RETURN]
    planned_above_home = plan.return_alt_m + plan.destination_up_m
    assert planned_above_home == pytest.approx(50.0)  # 30 m above a point 20 m above home
    assert cruise and all(abs(up - planned_above_home) <= 1.0 for up in cruise[len(cruise) // 4 :])


def test_fw_loiters_over_the_closer_rally_point() -> None:
    ap, handler, _store, _ = in_process_px4("fw", "1.16", (1500.0, 0.0, 90.0), RTL_TYPE=0)
    ap.missions.set_rally((rally_at(ap, 500, 0, up_m=10.0), rally_at(ap, -800, 0)))
    radius = float(ap.params.get("RTL_LOITER_RAD"))

    def circled(a: Autopilot) -> bool:
        return a.ret.phase is Phase.CIRCLING and a.sim_time - a.ret.phase_started_s > 120

    track = fly(ap, handler, circled, max_s=900)
    dest, plan = ap.ret.px4_destination, ap.ret.plan
    assert dest is not None and (dest.kind, dest.index) == (DestinationKind.RALLY, 0)
    # RTL_RETURN_ALT 100 (the SIH plane's) above a rally point 10 m up: 110 m above home
    assert plan is not None and plan.return_alt_m + plan.destination_up_m == pytest.approx(110)
    cruise = [up for *_, up, ph in track if ph is Phase.RETURN]
    tail = cruise[3 * len(cruise) // 4 :]  # once the climb (done on the way) has settled
    assert tail and all(abs(up - 110.0) <= 1.0 for up in tail)
    # The centre of the last full circle: the mean of a minute of track (one lap ≈ 36 s).
    lap = [(n, e) for t, n, e, _u, ph in track if ph is Phase.CIRCLING][-int(72 / 0.05) :]
    cn = sum(n for n, _ in lap) / len(lap)
    ce = sum(e for _, e in lap) / len(lap)
    acc = float(ap.params.get("NAV_ACC_RAD"))
    assert math.hypot(cn - 500, ce) <= acc + 1.0
    assert all(abs(math.hypot(n - 500, e) - radius) < 15 for n, e in lap)


def test_vtol_returns_to_the_closer_rally_point_and_lands() -> None:
    ap, handler, _store, _ = in_process_px4("vtol", "1.16", (200.0, 0.0, 30.0), RTL_LAND_DELAY=0.0)
    ap.missions.set_rally((rally_at(ap, 120, 60), rally_at(ap, -300, 0)))
    track = fly(ap, handler, landed)
    dest = ap.ret.px4_destination
    assert dest is not None and dest.index == 0
    _, n, e, _, _ = track[-1]
    assert math.hypot(n - 120, e - 60) <= float(ap.params.get("NAV_ACC_RAD")) + 1.0


@pytest.mark.parametrize(("release", "expected"), [("1.11", "rally"), ("1.16", "home")])
def test_rally_point_within_10_m_of_home(release: str, expected: str) -> None:
    ap, handler, _store, _ = in_process_px4("mc", release, (150.0, 0.0, 20.0), RTL_LAND_DELAY=0.0)
    ap.missions.set_rally((rally_at(ap, 6, 0),))
    track = fly(ap, handler, landed)
    assert ap.ret.px4_destination is not None and ap.ret.px4_destination.kind.value == expected
    _, n, _e, _, _ = track[-1]
    assert n == pytest.approx(6.0 if expected == "rally" else 0.0, abs=3.0)


@pytest.mark.parametrize(("release", "index"), [("1.11", 0), ("1.16", 1)])
def test_degree_metric_picks_differently(release: str, index: int) -> None:
    """Rally 1 is 100 m north of the vehicle, rally 2 80 m east: at 47° N raw degrees (v1.11)
    call the northern one closer."""
    ap, handler, _store, _ = in_process_px4("mc", release, (600.0, 600.0, 20.0), RTL_LAND_DELAY=0.0)
    ap.missions.set_rally((rally_at(ap, 700, 600), rally_at(ap, 600, 680)))
    track = fly(ap, handler, landed)
    assert ap.ret.px4_destination is not None and ap.ret.px4_destination.index == index
    _, n, e, _, _ = track[-1]
    assert (n, e) == pytest.approx((700, 600) if index == 0 else (600, 680), abs=3.0)


@pytest.mark.parametrize(
    ("rtl_type", "start", "kind", "where"),
    [
        (0, (0.0, 400.0), DestinationKind.HOME, (0, 0)),  # landing 100 m away is ignored
        (1, (250.0, 0.0), DestinationKind.MISSION_LAND, (0, 500)),  # home 250 m is ignored
        (3, (250.0, 0.0), DestinationKind.HOME, (0, 0)),  # the closest of home and landing
        (3, (0.0, 400.0), DestinationKind.MISSION_LAND, (0, 500)),
    ],
)
def test_rtl_types_0_1_3_with_a_mission_landing(
    rtl_type: int, start: tuple[float, float], kind: DestinationKind, where: tuple[float, float]
) -> None:
    """One mission landing (land item 500 m east of home), RTL_TYPE 0, 1 and 3 (no single start
    gives three different answers: RTL_TYPE 3's closest-of-all is always one of the others')."""
    ap, handler, _store, _ = in_process_px4("mc", "1.16", (*start, 30.0), RTL_TYPE=rtl_type,
                                            RTL_LAND_DELAY=0.0)
    ap.missions.set_mission(landing_items(ap, 0, 500))
    track = fly(ap, handler, landed, max_s=900)
    dest = ap.ret.px4_destination
    assert dest is not None and dest.kind is kind
    if kind is DestinationKind.MISSION_LAND:
        assert dest.path is ReturnPath.MISSION_LANDING
        # it flew the landing sequence: passed the approach waypoint 60 m short of the land item
        assert min(math.hypot(n + 60, e - 500) for _, n, e, _, _ in track) < 5.0
    _, n, e, _, _ = track[-1]
    assert math.hypot(n - where[0], e - where[1]) <= float(ap.params.get("NAV_ACC_RAD")) + 1.0


def test_frame_6_rally_point_hovers_in_place() -> None:
    ap, handler, _store, texts = in_process_px4("mc", "1.16", (150.0, 0.0, 20.0))
    ap.missions.set_rally((rally_at(ap, 90, 0, frame=6),))

    def a_while(a: Autopilot) -> bool:
        return a.sim_time > 30

    track = fly(ap, handler, a_while)
    assert ap.ret.px4_destination is not None and ap.ret.px4_destination.hovers
    assert "RTL: unsupported MAV_FRAME" in texts
    tail = track[len(track) // 2 :]
    assert all(abs(n - 150) < 3 and abs(up - 20) < MC_ALT_ACCEPTANCE_M for _, n, _e, up, _ in tail)
    assert ap.mode.px4_name == "AUTO.RTL" and ap.armed


def test_rtl_type_2_without_mission_hovers_in_place() -> None:
    ap, handler, _store, _ = in_process_px4("mc", "1.16", (150.0, 0.0, 20.0), RTL_TYPE=2)
    track = fly(ap, handler, lambda a: a.sim_time > 20)
    assert ap.ret.px4_destination is not None and ap.ret.px4_destination.path is ReturnPath.HOVER
    _, n, _e, up, _ = track[-1]
    assert abs(n - 150) < 3 and abs(up - 20) < 1


def test_rtl_type_2_flies_the_rest_of_the_mission_and_lands_on_its_landing() -> None:
    ap, handler, _store, _ = in_process_px4("mc", "1.16", (150.0, 0.0, 30.0), RTL_TYPE=2)
    ap.missions.set_mission(landing_items(ap, 0, 400))
    track = fly(ap, handler, landed, max_s=900)
    dest = ap.ret.px4_destination
    assert dest is not None and dest.path is ReturnPath.MISSION_FORWARD
    assert min(math.hypot(n - 200, e - 200) for _, n, e, _, _ in track) < 5.0  # item 1
    _, n, e, _, _ = track[-1]
    assert math.hypot(n, e - 400) <= float(ap.params.get("NAV_ACC_RAD")) + 1.0
