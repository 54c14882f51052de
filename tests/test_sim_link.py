"""The sim as MAVSDK sees it: discovery, parameters, commands' acks, several ground stations."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pytest
from mavsdk.asyncio.plugins.param import ParamError
from pymavlink.dialects.v20 import common as mavlink

from rtlctl.base.paramcodec import ParamType
from rtlctl.sim.params import MAIN_ONLY, PARAM_SPECS
from tests.conftest import SimFactory, SimProcess
from tests.mavsdk_client import mavsdk_client

if TYPE_CHECKING:
    from rtlctl.sim.link import GcsLink


@pytest.mark.parametrize(("vehicle", "vtype"), [("mc", "MULTICOPTER"), ("fw", "FIXED_WING")])
async def test_discovered_as_px4(sim_factory: SimFactory, vehicle: str, vtype: str) -> None:
    sim = sim_factory(vehicle=vehicle)
    async with mavsdk_client(sim.connect_url) as c:
        assert (await c.system.autopilot_type()).name == "PX4"
        assert (await c.system.vehicle_type()).name == vtype
        mode = await c.wait(c.telemetry.flight_mode, lambda m: m.name == "HOLD")
        assert mode.name == "HOLD"
        home = await c.wait(c.telemetry.home, lambda h: abs(h.latitude_deg) > 1)
        assert home.latitude_deg == pytest.approx(47.397742, abs=1e-6)
        assert home.absolute_altitude_m == pytest.approx(488.0, abs=0.01)
        assert not await c.telemetry.armed()
    sim.wait_for(r"^cmd MAV_CMD_REQUEST_MESSAGE from 245/190 -> ACCEPTED")


async def test_every_parameter_read_written_read_back(sim: SimProcess) -> None:
    async with mavsdk_client(sim.connect_url) as c:
        all_params = await c.param.get_all_params()
        ints = {p.name: p.value for p in all_params.int_params}
        floats = {p.name: p.value for p in all_params.float_params}
        assert not set(MAIN_ONLY) & (set(ints) | set(floats))  # PX4 main's, not 1.16's
        specs = [s for s in PARAM_SPECS if s.name not in MAIN_ONLY]
        for spec in specs:
            boot = spec.boot_value("mc")
            if spec.ptype is ParamType.INT32:
                assert spec.name in ints, spec.name
                assert ints[spec.name] == int(boot), spec.name
            else:
                assert spec.name in floats, spec.name
                assert floats[spec.name] == pytest.approx(boot), spec.name
        for spec in specs:
            if spec.ptype is ParamType.INT32:
                new_int = int(spec.boot_value("mc")) + 1
                await c.param.set_param_int(spec.name, new_int)
                assert await c.param.get_param_int(spec.name) == new_int
            else:
                new_float = spec.boot_value("mc") + 0.5
                await c.param.set_param_float(spec.name, new_float)
                assert await c.param.get_param_float(spec.name) == pytest.approx(new_float)
    assert sim.param("RTL_CONE_ANG") == 46
    assert sim.param("RTL_RETURN_ALT") == 30.5


async def test_out_of_range_stored_wrong_type_ignored_unknown_unanswered(sim: SimProcess) -> None:
    async with mavsdk_client(sim.connect_url) as c:
        await c.param.set_param_float("RTL_RETURN_ALT", -5.0)
        await c.param.set_param_int("RTL_CONE_ANG", 200)
        await c.param.set_param_float("RTL_LAND_DELAY", -3.0)
        assert await c.param.get_param_float("RTL_RETURN_ALT") == -5.0
        assert await c.param.get_param_int("RTL_CONE_ANG") == 200
        assert await c.param.get_param_float("RTL_LAND_DELAY") == -3.0
        with pytest.raises(ParamError) as wrong:
            await c.param.set_param_float("RTL_CONE_ANG", 30.0)
        assert wrong.value.result.name == "WRONG_TYPE"
        assert await c.param.get_param_int("RTL_CONE_ANG") == 200
        with pytest.raises(ParamError) as unknown:
            await c.param.set_param_float("RTL_NO_SUCH", 1.0)
        assert unknown.value.result.name in ("TIMEOUT", "PARAM_NAME_TOO_LONG", "UNKNOWN")
    assert sim.param("RTL_CONE_ANG") == 200


def _heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)


def test_latency_holds_each_packet_back_by_the_one_way_delay() -> None:
    """Driven by the link's own clock (`now`), so no wall-time assertion."""
    import socket

    from rtlctl.sim.link import GcsLink
    from tests.ports import free_udp_port

    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", port))
        gcs.settimeout(5)
        link = GcsLink(port, sysid=1, latency_s=0.3)
        try:
            link.now = 100.0
            link.send(_heartbeat())
            link.flush_outgoing()
            assert link.next_due() == pytest.approx(100.3)  # queued, not on the wire
            link.now = 100.29
            link.flush_outgoing()
            assert link.next_due() == pytest.approx(100.3)
            link.now = 100.3
            link.flush_outgoing()
            assert link.next_due() is None
            assert gcs.recv(512)[0] == 0xFD  # MAVLink 2 frame arrived
            # the way in is delayed the same
            gcs.sendto(gcs_bytes(), link.sock.getsockname())
            assert _drain_until_readable(link) == []
            link.now = 100.6 + 1e-6
            assert [m.get_type() for m in link.due_incoming()] == ["HEARTBEAT"]
        finally:
            link.close()


def gcs_bytes() -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    return bytes(_heartbeat().pack(mav))


def _drain_until_readable(link: GcsLink) -> list[Any]:  # pymavlink messages
    import select

    select.select([link.sock], [], [], 5)
    link.now = 100.3
    return link.read_socket()


def test_loss_drops_the_given_fraction_each_way_reproducibly_by_seed() -> None:
    from rtlctl.sim.link import GcsLink
    from tests.ports import free_udp_port

    def dropped(seed: int) -> int:
        link = GcsLink(free_udp_port(), sysid=1, loss=0.3, seed=seed)
        try:
            for _ in range(2000):
                link.send(_heartbeat())
            return link.dropped_out
        finally:
            link.close()

    first = dropped(5)
    assert 0.25 * 2000 < first < 0.35 * 2000
    assert dropped(5) == first  # --seed makes a run repeatable
