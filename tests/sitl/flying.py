"""Flying a real autopilot out before a test, from the independent ground station (pymavlink on
the other link), and judging what it flew afterwards. Generous deadlines, no sleeps."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

from tests.sitl.gcs import Fix, Gcs, north_east_m, offset

NAN = float("nan")
Home = tuple[float, float, float]  # lat, lon, AMSL
ARDUCOPTER_GUIDED = 4
ARDUCOPTER_LOITER = 5


def _later_than(t_s: float) -> Callable[[Fix], bool]:
    """A fix taken after `t_s` (a predicate bound now, not to a loop variable)."""
    return lambda f: f.t_s > t_s


def px4_take_off(gcs: Gcs, alt_m: float = 10.0) -> tuple[float, float, float]:
    """Arm and take off (NAV_TAKEOFF to `alt_m` above home); home (lat, lon, AMSL)."""
    home = gcs.home()
    assert gcs.command(400, 1) == 0, f"arming refused; {gcs.statustexts[-5:]}"
    assert gcs.command(22, 0, 0, 0, NAN, NAN, NAN, home[2] + alt_m) == 0
    gcs.wait_fix(f"climbed to {alt_m - 1:g} m", lambda f: f.rel_alt_m > alt_m - 1, 90)
    return home


def px4_go_to(gcs: Gcs, home: tuple[float, float, float], north_m: float, east_m: float,
              alt_m: float, timeout_s: float = 120, within_m: float = 3.0) -> Fix:
    """DO_REPOSITION (switching to Hold) to a point relative to home; there and slow."""
    lat, lon = offset(home[0], home[1], north_m, east_m)
    assert gcs.command_int(192, 0, -1, 1, 0, NAN, lat, lon, home[2] + alt_m) == 0

    def there(f: Fix) -> bool:
        n, e = north_east_m(home[0], home[1], f.lat_deg, f.lon_deg)
        return (math.hypot(n - north_m, e - east_m) < within_m
                and abs(f.rel_alt_m - alt_m) < 1.5 and f.ground_speed_m_s < 1.0)

    return gcs.wait_fix(f"at N {north_m:g} E {east_m:g} alt {alt_m:g}", there, timeout_s)


def px4_fly_out(gcs: Gcs, north_m: float, east_m: float, alt_m: float) -> Home:
    home = px4_take_off(gcs, min(alt_m, 10.0))
    px4_go_to(gcs, home, north_m, east_m, alt_m)
    return home


def px4_vtol_fixed_wing_out(gcs: Gcs, north_m: float, alt_m: float) -> tuple[float, float, float]:
    """Take off as a multicopter, transition to fixed-wing, fly to a point `north_m` out
    (loitering there as a plane)."""
    home = px4_take_off(gcs, 20.0)
    lat, lon = offset(home[0], home[1], north_m, 0.0)
    for _ in range(30):  # TEMPORARILY_REJECTED while the takeoff is still settling
        if gcs.command(3000, 4) == 0:
            break
        asked = time.monotonic()
        gcs.wait_fix("a second on, still flying", _later_than(asked + 1), 10)
    else:
        raise AssertionError(f"transition refused for 30 tries; {gcs.statustexts[-5:]}")
    gcs.wait_msg("EXTENDED_SYS_STATE", 90, lambda m: m.vtol_state == 4)  # MAV_VTOL_STATE_FW
    assert gcs.command_int(192, 0, -1, 1, 0, NAN, lat, lon, home[2] + alt_m) == 0

    def near(f: Fix) -> bool:
        n, e = north_east_m(home[0], home[1], f.lat_deg, f.lon_deg)
        return math.hypot(n - north_m, e) < 250 and abs(f.rel_alt_m - alt_m) < 5

    gcs.wait_fix(f"flying near N {north_m:g} as a plane", near, 180)
    return home


def arducopter_fly_out(gcs: Gcs, north_m: float, east_m: float, alt_m: float) -> Home:
    """GUIDED, arm, take off, then a position target relative to home; there and slow."""
    home = gcs.home()
    deadline = time.monotonic() + 180
    while True:  # on a loaded machine the EKF may want longer than start.sh's wait
        assert gcs.command(176, 1, ARDUCOPTER_GUIDED) == 0
        if gcs.command(400, 1) == 0 and gcs.command(22, 0, 0, 0, 0, 0, 0, min(alt_m, 10)) == 0:
            break
        assert time.monotonic() < deadline, f"ArduCopter never took off; {gcs.statustexts[-5:]}"
        asked = time.monotonic()
        gcs.wait_fix("a second on", _later_than(asked + 1), 10)
    gcs.wait_fix("climbed", lambda f: f.rel_alt_m > min(alt_m, 10) - 1, 90)
    lat, lon = offset(home[0], home[1], north_m, east_m)

    def there(f: Fix) -> bool:
        gcs.m.mav.set_position_target_global_int_send(
            0, gcs.sysid, 1, 6, 0b110111111000, round(lat * 1e7), round(lon * 1e7), alt_m,
            0, 0, 0, 0, 0, 0, 0, 0)
        n, e = north_east_m(home[0], home[1], f.lat_deg, f.lon_deg)
        return (math.hypot(n - north_m, e - east_m) < 3 and abs(f.rel_alt_m - alt_m) < 1.5
                and f.ground_speed_m_s < 1.0)

    gcs.wait_fix(f"at N {north_m:g} E {east_m:g}", there, 120)
    return home


@dataclass(frozen=True)
class Flown:
    """What the vehicle flew, from the independent link: the altitude it cruised at (median
    above home over the part of the way where it moved horizontally, away from both ends)
    and where it ended."""

    cruise_alt_m: float
    peak_alt_m: float
    end_north_m: float
    end_east_m: float
    end_alt_m: float


def flown(track: list[Fix], home: tuple[float, float, float],
          start: tuple[float, float], dest: tuple[float, float]) -> Flown:
    def ne(f: Fix) -> tuple[float, float]:
        return north_east_m(home[0], home[1], f.lat_deg, f.lon_deg)

    leg = math.hypot(dest[0] - start[0], dest[1] - start[1])
    cruise = []
    for f in track:
        n, e = ne(f)
        from_start = math.hypot(n - start[0], e - start[1])
        to_dest = math.hypot(n - dest[0], e - dest[1])
        if from_start > 0.3 * leg and to_dest > 0.3 * leg and f.ground_speed_m_s > 1.0:
            cruise.append(f.rel_alt_m)
    assert cruise, "the vehicle never cruised between start and destination"
    n, e = ne(track[-1])
    return Flown(statistics.median(cruise), max(f.rel_alt_m for f in track), n, e,
                 track[-1].rel_alt_m)
