"""The monitor measured against a destination other than home (issue 10 item 4): distance, phases
and the landing against the rally point; "PX4 is heading home, not to rally 2"; the summary."""

from __future__ import annotations

import math

from rtlctl.base.errors import ExitCode
from rtlctl.base.snapshot import LandedState, Snapshot
from rtlctl.base.waypoints import RallyPoint
from rtlctl.core.destination import GeoPoint, choose_destination, plan_to_destination
from rtlctl.core.monitor import Monitor, MonitorConfig, MonitorState, Warn
from rtlctl.core.returnlogic import Phase, Plan, ReturnParams, Rule, offset_deg
from rtlctl.ui import dashboard
from tests.replay_support import HOME, snap

PARAMS = ReturnParams.from_px4(
    {
        "RTL_RETURN_ALT": 30,
        "RTL_DESCEND_ALT": 10,
        "RTL_LAND_DELAY": 0,
        "NAV_ACC_RAD": 2,
        "RTL_CONE_ANG": 0,
    },
    base=ReturnParams.px4_defaults(Rule.PX4_1_16),
)
# Rally point 2: 120 m N, 80 m E of home, 20 m above it; 85 m from the vehicle at 150 m N, and
# off the line home, so a vehicle heading home is visibly not heading to it.
RALLY_N, RALLY_E, RALLY_UP = 120.0, 80.0, 20.0


def rally_plan() -> Plan:
    far = offset_deg(HOME.lat_deg, HOME.lon_deg, 0.0, 400.0)
    near = offset_deg(HOME.lat_deg, HOME.lon_deg, RALLY_N, RALLY_E)
    vehicle = offset_deg(HOME.lat_deg, HOME.lon_deg, 150.0, 0.0)
    dest = choose_destination(
        rule=Rule.PX4_1_16,
        rtl_type=0,
        vehicle=GeoPoint(*vehicle, HOME.alt_amsl_m + 15),
        home=HOME,
        rally_points=[RallyPoint(*far, 0.0, 3), RallyPoint(*near, RALLY_UP, 3)],
    )
    assert dest.index == 1
    return plan_to_destination(dest, HOME.alt_amsl_m + 15, params=PARAMS, rule=Rule.PX4_1_16)


def run(plan: Plan, snaps: list[Snapshot]) -> tuple[Monitor, list[MonitorState]]:
    assert plan.destination is not None
    config = MonitorConfig(plan=plan, home=plan.destination.point, real_home=HOME)
    monitor = Monitor(config, snaps[0].time_s)
    states = []
    for s in snaps:
        states.append(monitor.update(s))
        if states[-1].outcome is not None:
            break
    return monitor, states


def flight_to(
    north_end: float, east_end: float, up_cruise: float, dt: float = 0.2
) -> list[Snapshot]:
    """Climb at 150 m N, fly straight to the end point, descend and land (ground = home level)."""
    out: list[Snapshot] = []
    t, n, e, up = 0.0, 150.0, 0.0, 15.0
    while up < up_cruise - 0.05:
        up = min(up_cruise, up + 3 * dt)
        t += dt
        out.append(snap(t, n, e, up, vel=(0, 0, -3)))
    while math.hypot(north_end - n, east_end - e) > 0.3:
        d = math.hypot(north_end - n, east_end - e)
        step = min(5 * dt, d)
        vn, ve = 5 * (north_end - n) / d, 5 * (east_end - e) / d
        n += (north_end - n) / d * step
        e += (east_end - e) / d * step
        t += dt
        out.append(snap(t, n, e, up, vel=(vn, ve, 0)))
    while up > 0.05:
        up = max(0.0, up - 1.2 * dt)
        t += dt
        out.append(snap(t, n, e, up, vel=(0, 0, 1.2)))
    for _ in range(3):
        t += dt
        out.append(snap(t, n, e, 0, landed=LandedState.ON_GROUND))
    return out


def test_flight_to_the_rally_point_lands_there_and_conforms() -> None:
    plan = rally_plan()
    assert plan.return_alt_m + plan.destination_up_m == 50.0  # 30 m above a point 20 m up
    monitor, states = run(plan, flight_to(RALLY_N, RALLY_E, 50.0))
    seen = [s.phase for s in states]
    assert Phase.RETURN in seen and seen[-1] is Phase.LANDED
    assert all(not s.warnings for s in states)
    in_return = [s for s in states if s.phase is Phase.RETURN]
    assert in_return[0].distance_m is not None and abs(in_return[0].distance_m - 85.4) < 1
    cruising = [s for s in in_return if (s.distance_m or 0) > 3]
    assert cruising and all(abs((s.altitude_m or 0) - 30) <= 0.8 for s in cruising)  # above it
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.OK
    assert outcome.reason.startswith("landed 0.") and "from rally point 2 (144 m from home)" in (
        outcome.reason
    )
    summary = monitor.summary()
    assert summary.destination == "rally point 2"
    assert (
        summary.landing_home_distance_m is not None
        and abs(summary.landing_home_distance_m - 144.2) < 1
    )
    lines = dashboard.summary_lines(summary)
    assert any(
        "landing distance from rally point 2 0." in ln and "from home 144." in ln for ln in lines
    )


def test_heading_home_instead_of_the_rally_point_is_said_so() -> None:
    """PX4 1.16 sometimes returns home with a rally point set (§9): not 'off course'."""
    plan = rally_plan()
    _monitor, states = run(plan, flight_to(0.0, 0.0, 50.0))
    kinds = {k for s in states for k, _ in s.warnings}
    assert Warn.HEADING_HOME in kinds and Warn.HEADING_AWAY not in kinds
    text = next(t for s in states for k, t in s.warnings if k is Warn.HEADING_HOME)
    assert text.startswith("PX4 is heading home, not to rally point 2")
    outcome = states[-1].outcome
    assert outcome is not None and outcome.code is ExitCode.OK
    assert "landed 0.0 m from home, not at rally point 2" in outcome.reason


def test_dashboard_shows_the_arrow_and_status_lines_name_the_destination() -> None:
    plan = rally_plan()
    assert dashboard.target_label(plan) == "→ rally 2"
    _, states = run(plan, flight_to(RALLY_N, RALLY_E, 50.0)[:3])
    line = dashboard.status_line(states[-1], plan=plan)
    assert "→ rally 2 85 m" in line
    ctx = dashboard.Context(plan, "multicopter · PX4 1.16.0", "the vehicle runs PX4 1.16.0")
    record = dashboard.plan_record(ctx)
    assert record["destination"]["label"] == "rally point 2"
    assert "85 m from rally point 2" in dashboard.plan_lines(ctx)[2]
