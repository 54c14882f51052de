"""PX4 sends texts longer than STATUSTEXT's 50 bytes in chunks; MAVSDK must get them whole."""

from __future__ import annotations

import asyncio

from rtlctl.vehicle import connect
from tests.conftest import SimFactory


async def test_long_rtl_text_arrives_whole_through_mavsdk(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(150, 0, 20), speedup=5)
    async with connect(sim.connect_url, 10) as vehicle:
        texts = vehicle.status_texts()

        async def first_rtl_text() -> str:
            async for text in texts:
                if text.startswith("RTL: start return"):
                    return text
            raise AssertionError("stream ended")

        waiter = asyncio.create_task(first_rtl_text())
        await vehicle.return_to_launch()
        text = await asyncio.wait_for(waiter, 30)
        # 51 characters: one 50-byte chunk and a second one, reassembled by MAVSDK.
        assert text == "RTL: start return at 518 m (30 m above destination)"
