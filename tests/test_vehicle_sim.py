"""The adapter against `rtlctl sim` (real MAVSDK over UDP): discovery, actions, refusals."""

from __future__ import annotations

import pytest

from rtlctl.base.errors import ExitCode
from rtlctl.base.snapshot import FlightMode
from rtlctl.vehicle import connect
from rtlctl.vehicle.actions import CommandRefusedError
from tests.conftest import SimFactory, SimProcess, until_snapshot, wait_until


async def test_discovers_the_sim_as_px4(sim: SimProcess) -> None:
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        info = await vehicle.info()
        assert (info.autopilot, info.vehicle_type, info.release) == ("PX4", "mc", "1.16.0")
        assert await vehicle.wait_for_telemetry(5.0)
        snap = vehicle.snapshot()
        assert snap.home is not None and snap.position is not None and not snap.armed


async def test_return_while_disarmed_is_accepted(sim: SimProcess) -> None:
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        await vehicle.return_to_launch()
        snap = await until_snapshot(vehicle, lambda s: s.flight_mode is FlightMode.RETURN,
                                    10, "mode RETURN")
        assert not snap.armed


async def test_no_rtl_sim_answers_return_with_unsupported(sim_factory: SimFactory) -> None:
    sim = sim_factory(no_rtl=True)
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        with pytest.raises(CommandRefusedError) as err:
            await vehicle.return_to_launch()
        # everything else still works on such an autopilot
        await vehicle.hold()
        await vehicle.set_position_mode()
    assert err.value.result == "UNSUPPORTED"
    assert err.value.exit_code == ExitCode.REFUSED


@pytest.mark.flight
async def test_arm_takeoff_goto_hold_land(sim_factory: SimFactory) -> None:
    sim = sim_factory(speedup=20)
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        await vehicle.wait_for_telemetry(5.0)
        await vehicle.arm()
        await vehicle.takeoff()
        await until_snapshot(vehicle, lambda s: s.in_air and (s.alt_rel_m or 0) > 1.5, 15,
                             "airborne")
        home = vehicle.snapshot().home
        assert home is not None
        # goto: the sim flies there (~22 m north, 10 m up) and stays
        await vehicle.goto(home.lat_deg + 0.0002, home.lon_deg, home.alt_amsl_m + 10)
        there = wait_until(lambda: (s := sim.state())["n"] > 21 and abs(s["up"] - 10) < 0.5
                           and s["ground_speed"] < 0.3 and s, 30, what="arrival at the goto")
        assert abs(there["e"]) < 1.0
        # hold: a vehicle on its way to a farther point stops short of it
        await vehicle.goto(home.lat_deg + 0.0006, home.lon_deg, home.alt_amsl_m + 10)
        wait_until(lambda: sim.state()["n"] > 35, 30, what="on the way to the second goto")
        await vehicle.hold()
        held = wait_until(lambda: (s := sim.state())["ground_speed"] < 0.2 and s, 30,
                          what="stopped in Hold")
        assert held["mode"] == "AUTO.LOITER" and 35 < held["n"] < 62
        # land: straight down where it is, not at home
        await vehicle.land()
        landed = wait_until(lambda: (s := sim.state())["landed"] and s, 60, what="touchdown")
        assert abs(landed["n"] - held["n"]) < 2.0 and landed["up"] < 0.5
        with pytest.raises(CommandRefusedError):
            await vehicle.transition_to_fixedwing()  # a quad is no VTOL
