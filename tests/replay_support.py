"""Snapshots for monitor and dashboard tests: replays of the real PX4 flights, and synthetic ones.

The real flights (tests/data, PX4 1.16.0 SITL) are the strongest test the phase inference
gets: they are what a real navigator did, not what returnlogic says it should do.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator
from dataclasses import replace

from rtlctl.base.snapshot import FlightMode, GeoPoint, LandedState, Snapshot, VtolState
from rtlctl.core.returnlogic import Airframe, Plan, ReturnParams, Rule, offset_deg, plan_return
from tests.datafiles import flight_file

HOME = GeoPoint(47.397742, 8.545594, 488.0)

_MODES = {
    "RTL": FlightMode.RETURN,
    "LOITER": FlightMode.HOLD,
    "TAKEOFF": FlightMode.TAKEOFF,
    "LAND": FlightMode.LAND,
    "POSCTL": FlightMode.POSCTL,
    "": FlightMode.UNKNOWN,
}
_LANDED = {1: LandedState.ON_GROUND, 2: LandedState.IN_AIR, 3: LandedState.TAKING_OFF,
           4: LandedState.LANDING}
_VTOL = {3: VtolState.MC, 4: VtolState.FW, 1: VtolState.TRANSITION_TO_FW,
         2: VtolState.TRANSITION_TO_MC}

# Boot values of the SIH airframes (px4-reference.md §8) with RTL_RETURN_ALT 45 as flown.
FLIGHT_PARAMS = {
    "quad": ({"RTL_RETURN_ALT": 45, "RTL_DESCEND_ALT": 10, "RTL_LAND_DELAY": 0,
              "RTL_MIN_DIST": 10, "RTL_CONE_ANG": 45, "NAV_ACC_RAD": 2, "RTL_LOITER_RAD": 80},
             Airframe.MC),
    "plane": ({"RTL_RETURN_ALT": 45, "RTL_DESCEND_ALT": 100, "RTL_LAND_DELAY": -1,
               "RTL_MIN_DIST": 10, "RTL_CONE_ANG": 45, "NAV_ACC_RAD": 10, "RTL_LOITER_RAD": 80},
              Airframe.FW),
    "vtol": ({"RTL_RETURN_ALT": 45, "RTL_DESCEND_ALT": 30, "RTL_LAND_DELAY": 0,
              "RTL_MIN_DIST": 10, "RTL_CONE_ANG": 45, "NAV_ACC_RAD": 10, "RTL_LOITER_RAD": 80},
             Airframe.VTOL),
}


def snap(
    t: float,
    north: float,
    east: float,
    up: float,
    *,
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    mode: FlightMode = FlightMode.RETURN,
    armed: bool = True,
    landed: LandedState = LandedState.IN_AIR,
    vtol: VtolState = VtolState.UNDEFINED,
    hb_age: float = 0.3,
    connected: bool = True,
    home: GeoPoint = HOME,
) -> Snapshot:
    lat, lon = offset_deg(home.lat_deg, home.lon_deg, north, east)
    return Snapshot(
        time_s=t,
        connected=connected,
        position=GeoPoint(lat, lon, home.alt_amsl_m + up),
        alt_rel_m=up,
        home=home,
        velocity_ned_m_s=vel,
        flight_mode=mode,
        armed=armed,
        in_air=landed is not LandedState.ON_GROUND,
        landed_state=landed,
        vtol_state=vtol,
        battery_percent=80.0,
        battery_voltage_v=15.9,
        gps_fix_type=3,
        satellites=12,
        hdop=0.8,
        heartbeat_age_s=hb_age,
        link_loss_percent=0.0,
    )


def flight_rows(name: str) -> list[dict[str, str]]:
    with flight_file(name).open() as f:
        return list(csv.DictReader(f))


def replay(name: str) -> tuple[Plan, list[Snapshot]]:
    """The Return part of a recorded flight as snapshots, and the plan PX4 1.16 flies from there.

    Velocity north/east is the position's finite difference (the CSV has only ground speed).
    """
    rows = flight_rows(name)
    start = next(i for i, r in enumerate(rows) if r["mode"] == "RTL")
    rows = rows[start:]
    values, airframe = FLIGHT_PARAMS[name]
    snaps: list[Snapshot] = []
    for i, r in enumerate(rows):
        j = min(i + 1, len(rows) - 1)
        k = j - 1 if j > 0 else 0
        dt = float(rows[j]["t_s"]) - float(rows[k]["t_s"]) or 1.0
        vn = (float(rows[j]["north_m"]) - float(rows[k]["north_m"])) / dt
        ve = (float(rows[j]["east_m"]) - float(rows[k]["east_m"])) / dt
        snaps.append(
            snap(
                float(r["t_s"]),
                float(r["north_m"]),
                float(r["east_m"]),
                float(r["alt_rel_m"]),
                vel=(vn, ve, float(r["vz_down_m_s"])),
                mode=_MODES.get(r["mode"], FlightMode.OTHER),
                armed=r["armed"] == "1",
                landed=_LANDED.get(int(r["landed_state"]), LandedState.UNKNOWN),
                vtol=_VTOL.get(int(r["vtol_state"]), VtolState.UNDEFINED),
            )
        )
    first = snaps[0]
    assert first.position is not None and first.alt_rel_m is not None
    from rtlctl.core.monitor import distance_to

    plan = plan_return(
        distance_m=distance_to(HOME, first.position),
        altitude_m=first.alt_rel_m,
        params=ReturnParams.from_px4(
            values, base=ReturnParams.px4_defaults(Rule.PX4_1_16, airframe)
        ),
        rule=Rule.PX4_1_16,
        airframe=airframe,
        in_fixed_wing=first.vtol_state is VtolState.FW,
    )
    return plan, snaps


def synthetic_mc_return(
    plan: Plan, *, north0: float, up0: float, dt: float = 0.2, cruise: float = 5.0
) -> Iterator[Snapshot]:
    """A multicopter flying `plan` ideally from (north0, 0, up0): climb, cruise, descend, land."""
    t, n, up = 0.0, north0, up0
    ret = plan.return_alt_m
    while up < ret - 0.05:
        up = min(ret, up + 3.0 * dt)
        t += dt
        yield snap(t, n, 0.0, up, vel=(0.0, 0.0, -3.0))
    while n > 0.3:
        n = max(0.0, n - cruise * dt)
        t += dt
        yield snap(t, n, 0.0, up, vel=(-cruise, 0.0, 0.0))
    while up > 0.05:
        up = max(0.0, up - 1.2 * dt)
        t += dt
        yield snap(t, n, 0.0, up, vel=(0.0, 0.0, 1.2))
    for _ in range(3):
        t += dt
        yield snap(t, n, 0.0, 0.0, landed=LandedState.ON_GROUND)


def with_time(s: Snapshot, t: float) -> Snapshot:
    return replace(s, time_s=t)


def angle_deg(n: float, e: float) -> float:
    return math.degrees(math.atan2(e, n))
