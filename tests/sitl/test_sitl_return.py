"""`plan` against the return the real autopilot then flies, `return --watch` to touchdown, and
the forced fallback, on PX4 main and ArduCopter 4.5.7. What was flown is measured on the other
link (pymavlink), not taken from rtlctl's own summary."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import pytest

from tests.sitl.autopilots import Autopilot
from tests.sitl.conftest import Autopilots, explain, rtlctl
from tests.sitl.flying import arducopter_fly_out, flown, px4_fly_out
from tests.sitl.gcs import Gcs, north_east_m

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(600)]

ALT_TOLERANCE_M = 0.5  # plan vs the altitude flown
LANDING_TOLERANCE_M = 3.0  # where it touched down vs the planned destination
PX4_OFFBOARD = 6 << 16
PX4_HOLD = (4 << 16) | (3 << 24)
PX4_RETURN = (4 << 16) | (5 << 24)
AC_GUIDED, AC_LOITER, AC_RTL = 4, 5, 6
# a quick but faithful quad: return 20 m, descend to 6 m, land at PX4's default speed
PX4_QUICK: dict[str, float] = {"RTL_RETURN_ALT": 20, "RTL_DESCEND_ALT": 6, "RTL_LAND_DELAY": 0}


def plan_json(ap: Autopilot) -> dict[str, Any]:
    proc = rtlctl(ap, "plan", "--json")
    assert proc.returncode == 0, explain(proc, ap)
    return dict(json.loads(proc.stdout))


def destination_ne(plan: dict[str, Any]) -> tuple[float, float]:
    dest = plan["plan"]["destination"]
    if dest is None or dest.get("kind", "home") == "home":
        return (0.0, 0.0)
    return (float(dest["north_m"]), float(dest["east_m"]))


def fly_return_and_compare(ap: Autopilot, gcs: Gcs, home: tuple[float, float, float],
                           start_ne: tuple[float, float], *extra: str) -> dict[str, Any]:
    """plan, then return --watch to its end; the flown cruise altitude within 0.5 m of the
    plan and the touchdown on the planned destination. The plan, for more checks."""
    plan = plan_json(ap)
    dest = destination_ne(plan)
    t0 = time.monotonic()
    proc = rtlctl(ap, "return", "--watch", "--yes", "--json", *extra, timeout_s=400)
    assert proc.returncode == 0, explain(proc, ap)
    gcs.wait_disarmed(60)
    got = flown(gcs.track_since(t0), home, start_ne, dest)
    want = float(plan["plan"]["return_altitude_above_home_m"])
    assert abs(got.cruise_alt_m - want) <= ALT_TOLERANCE_M, (got, want)
    miss = math.hypot(got.end_north_m - dest[0], got.end_east_m - dest[1])
    assert miss <= LANDING_TOLERANCE_M, (got, dest)
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["event"] == "summary" and summary["final_phase"] == "LANDED", summary
    return plan


def test_px4_quad_plan_matches_the_return_flown_home(autopilots: Autopilots) -> None:
    ap = autopilots.px4("quadx", params=PX4_QUICK)
    gcs = autopilots.gcs(ap)
    home = px4_fly_out(gcs, 60, 0, 12)
    plan = fly_return_and_compare(ap, gcs, home, (60, 0))
    assert plan["plan"]["destination"] is None or plan["plan"]["destination"]["kind"] == "home"
    assert PX4_RETURN in gcs.modes


def test_px4_quad_plan_matches_the_return_flown_to_a_rally_point(
        autopilots: Autopilots, tmp_path: Path) -> None:
    """PX4 main reports frame 6 for a frame-3 rally point and flies to it correctly
    (px4-reference.md §10): rtlctl must store it, plan it and let Return fly there."""
    ap = autopilots.px4("quadx", params=PX4_QUICK)
    gcs = autopilots.gcs(ap)
    rally = tmp_path / "rally.yaml"
    rally.write_text("points:\n  - {north_m: 40, east_m: 40, up_m: 0}\n")
    stored = rtlctl(ap, "rally", "set", str(rally), "--yes")
    assert stored.returncode == 0, explain(stored, ap)
    home = px4_fly_out(gcs, 60, 0, 12)
    plan = fly_return_and_compare(ap, gcs, home, (60, 0))
    dest = plan["plan"]["destination"]
    assert dest is not None and dest["kind"] == "rally", dest


def test_arducopter_plan_matches_the_return_flown(autopilots: Autopilots) -> None:
    ap = autopilots.arducopter()
    gcs = autopilots.gcs(ap)
    home = arducopter_fly_out(gcs, 50, 0, 8)
    plan = fly_return_and_compare(ap, gcs, home, (50, 0))
    assert plan["vehicle"]["autopilot"] == "ArduPilot"
    assert AC_RTL in gcs.modes


def test_px4_forced_fallback_flies_offboard_and_ends_in_hold(autopilots: Autopilots) -> None:
    ap = autopilots.px4("quadx", params=PX4_QUICK)
    gcs = autopilots.gcs(ap)
    home = px4_fly_out(gcs, 50, 0, 12)
    t0 = time.monotonic()
    proc = rtlctl(ap, "return", "--watch", "--yes", "--json", "--fallback", "force",
                  timeout_s=400)
    assert proc.returncode == 0, explain(proc, ap)
    assert PX4_OFFBOARD in gcs.modes, gcs.modes
    assert PX4_RETURN not in gcs.modes
    gcs.wait_msg("HEARTBEAT", 30, lambda h: h.custom_mode == PX4_HOLD)
    end = gcs.track_since(t0)[-1]
    n, e = north_east_m(home[0], home[1], end.lat_deg, end.lon_deg)
    assert math.hypot(n, e) < LANDING_TOLERANCE_M and end.rel_alt_m < 1.0, end


def test_arducopter_forced_fallback_flies_guided(autopilots: Autopilots) -> None:
    ap = autopilots.arducopter()
    gcs = autopilots.gcs(ap)
    home = arducopter_fly_out(gcs, 40, 0, 8)
    gcs.modes.clear()
    t0 = time.monotonic()
    proc = rtlctl(ap, "return", "--watch", "--yes", "--json", "--fallback", "force",
                  timeout_s=400)
    assert proc.returncode == 0, explain(proc, ap)
    assert AC_GUIDED in gcs.modes and AC_RTL not in gcs.modes, gcs.modes
    end = gcs.track_since(t0)[-1]
    n, e = north_east_m(home[0], home[1], end.lat_deg, end.lon_deg)
    assert math.hypot(n, e) < LANDING_TOLERANCE_M and end.rel_alt_m < 1.0, end


def test_px4_return_refused_on_the_ground_sends_nothing(autopilots: Autopilots) -> None:
    """A user error against the real PX4: one line, exit 4, still disarmed in its mode."""
    ap = autopilots.px4("quadx")
    gcs = autopilots.gcs(ap)
    mode = gcs.custom_mode()
    proc = rtlctl(ap, "return", "--yes")
    assert proc.returncode == 4, explain(proc, ap)
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not gcs.armed() and gcs.custom_mode() == mode
