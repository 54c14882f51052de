"""The adapter's available-modes probe over real MAVSDK against `rtlctl sim`."""

from __future__ import annotations

import pytest

from rtlctl.vehicle import connect
from rtlctl.vehicle.capabilities import (
    PX4_RTL_CUSTOM_MODE,
    available_modes,
    has_return_mode,
    is_complete,
    is_offboard,
    is_return,
)
from tests.conftest import SimFactory


async def test_normal_px4_lists_return_and_offboard(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc")
    async with connect(sim.connect_url, 10) as vehicle:
        modes = await available_modes(vehicle, 5)
        assert modes is not None and is_complete(modes) and len(modes) == 25
        assert [m.index for m in modes] == list(range(1, 26))
        (rtl,) = [m for m in modes if is_return(m, px4=True)]
        assert rtl.custom_mode == PX4_RTL_CUSTOM_MODE and rtl.standard_mode == 5 and rtl.selectable
        assert any(is_offboard(m, px4=True) and m.name == "Offboard" for m in modes)
        assert await has_return_mode(vehicle, 5) is True
    # Asking changed nothing: the vehicle is still holding on the ground, disarmed.
    state = sim.state()
    assert state["mode"] == "AUTO.LOITER" and not state["armed"]


async def test_no_rtl_is_told_apart(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", no_rtl=True)
    async with connect(sim.connect_url, 10) as vehicle:
        modes = await available_modes(vehicle, 5)
        assert modes is not None and is_complete(modes)
        assert not any(is_return(m, px4=True) for m in modes)
        assert any(is_offboard(m, px4=True) for m in modes)
        assert await has_return_mode(vehicle, 5) is False


async def test_px4_1_13_does_not_support_the_protocol(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", px4_version="1.13")
    async with connect(sim.connect_url, 10) as vehicle:
        assert await available_modes(vehicle, 5) is None
        assert await has_return_mode(vehicle, 5) is None


@pytest.mark.parametrize("no_rtl", [False, True])
async def test_lossy_link_still_gets_the_whole_list(
    sim_factory: SimFactory, no_rtl: bool
) -> None:
    sim = sim_factory(vehicle="mc", loss=0.3, seed=3, no_rtl=no_rtl)
    async with connect(sim.connect_url, 15) as vehicle:
        modes = await available_modes(vehicle, 20)
        assert modes is not None and is_complete(modes)
        assert await has_return_mode(vehicle, 20) is (not no_rtl)
