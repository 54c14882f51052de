"""The adapter against `rtlctl sim` (real MAVSDK over UDP): discovery, actions, refusals."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from rtlctl.errors import ExitCode
from rtlctl.snapshot import FlightMode
from rtlctl.vehicle import connect
from rtlctl.vehicle.actions import CommandRefusedError

SimFactory = Callable[..., Any]


async def test_discovers_the_sim_as_px4(sim: Any) -> None:
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        info = await vehicle.info()
        assert (info.autopilot, info.vehicle_type, info.release) == ("PX4", "mc", "1.16.0")
        assert await vehicle.wait_for_telemetry(5.0)
        snap = vehicle.snapshot()
        assert snap.home is not None and snap.position is not None and not snap.armed


async def test_return_while_disarmed_is_accepted(sim: Any) -> None:
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        await vehicle.return_to_launch()
        async for snap in vehicle.snapshots(rate_hz=10):
            if snap.flight_mode is FlightMode.RETURN:
                break
        assert not vehicle.snapshot().armed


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
        async for snap in vehicle.snapshots(rate_hz=10):
            if snap.in_air and (snap.alt_rel_m or 0) > 1.5:
                break
        home = vehicle.snapshot().home
        assert home is not None
        await vehicle.goto(home.lat_deg + 0.0002, home.lon_deg, home.alt_amsl_m + 10)
        await vehicle.hold()
        await vehicle.land()
        with pytest.raises(CommandRefusedError):
            await vehicle.transition_to_fixedwing()  # a quad is no VTOL
