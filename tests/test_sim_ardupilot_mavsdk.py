"""`rtlctl sim --autopilot ardupilot` end to end: the real MAVSDK (and pymavlink as a second,
independent ground station) over UDP on 127.0.0.1 against the sim subprocess.

What is pinned is what ardupilot-reference.md measured on ArduCopter 4.6.3's SITL: identity,
mode numbers and the extra heartbeat, C-cast parameters and MAVSDK's misreports, silent streams
until asked, the SITL crash, BRAKE after hold(), and RTL flown at the pure rule's altitude.
"""

from __future__ import annotations

import asyncio
import math
import os
import struct
import time
from typing import Any

import pytest
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.offboard import PositionNedYaw
from mavsdk.asyncio.plugins.param import ParamError

from rtlctl.core.arducopter_rtl import ArduCopterParams, target_altitude
from tests.conftest import SimFactory, SimProcess, wait_until
from tests.mavsdk_client import Client, mavsdk_client
from tests.ports import free_udp_port
from tests.pymavlink_gcs import gcs, read_param

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

pytestmark = pytest.mark.flight

INT32, REAL32 = 6, 9
C_CAST = mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
BYTEWISE = mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def ardu_sim(sim_factory: SimFactory, **kw: Any) -> tuple[SimProcess, int]:
    """An ArduCopter sim sending to two ground stations: MAVSDK on the first, pymavlink on
    the second port (returned)."""
    ports = [free_udp_port(), free_udp_port()]
    kw.setdefault("speedup", 20)
    return sim_factory(autopilot="ardupilot", gcs_ports=ports, **kw), ports[1]


def collect(m: Any, seconds: float) -> list[Any]:
    out: list[Any] = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = m.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out


# -- identity and modes -----------------------------------------------------------------------


async def test_discovered_as_arducopter_4_6_3(sim_factory: SimFactory) -> None:
    sim, port2 = ardu_sim(sim_factory)
    with gcs(port2) as m:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 3, 0)  # quad, ArduPilot, STABILIZE
        assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        m.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE
        ver = m.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=5)
        assert ver.flight_sw_version == 0x040603FF  # 4.6.3, official
        assert ver.capabilities & C_CAST and not ver.capabilities & BYTEWISE
    async with mavsdk_client(sim.connect_url) as c:
        assert (await c.system.autopilot_type()).name == "ARDUPILOT"


async def test_mode_numbers_extra_heartbeat_and_set_mode_never_acked(
    sim_factory: SimFactory,
) -> None:
    sim, port2 = ardu_sim(sim_factory, start=(30, 0, 15))
    with gcs(port2) as m:
        collect(m, 0.2)
        for number in (4, 17, 6, 5):  # GUIDED, BRAKE, RTL, LOITER
            m.mav.command_long_send(1, 1, 176, 0, 1, number, 0, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack is not None and ack.result == 0
            # The very next message is the extra HEARTBEAT with the new mode (nothing else
            # streams: the rates are 0), not the next 1 Hz one.
            nxt = m.recv_match(blocking=True, timeout=5)
            assert nxt.get_type() == "HEARTBEAT" and nxt.custom_mode == number
            assert sim.state()["custom_mode"] == number
        acks_before = sim.stats()["sent"].get("COMMAND_ACK", 0)
        m.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
        wait_until(lambda: sim.state()["mode"] == "GUIDED", 60)
        assert sim.stats()["sent"].get("COMMAND_ACK", 0) == acks_before


async def test_rates_are_zero_until_asked(sim_factory: SimFactory) -> None:
    sim, port2 = ardu_sim(sim_factory, start=(50, 0, 20))
    with gcs(port2) as m:
        kinds = {msg.get_type() for msg in collect(m, 1.5)}
        assert kinds <= {"HEARTBEAT"}, kinds
        m.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_POSITION, 5, 1)
        pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=5)
        assert pos is not None and pos.relative_alt == pytest.approx(20000, abs=50)
    async with mavsdk_client(sim.connect_url) as c:
        await c.telemetry.set_rate_position(10)
        p = await c.wait(c.telemetry.position, lambda p: p.relative_altitude_m > 19)
        assert p.relative_altitude_m == pytest.approx(20, abs=0.1)


# -- parameters ------------------------------------------------------------------------------


async def test_parameter_encoding_and_mavsdks_misreports(sim_factory: SimFactory) -> None:
    sim, port2 = ardu_sim(sim_factory)
    async with mavsdk_client(sim.connect_url) as c:
        assert await c.param.get_param_int("RTL_ALT") == 1500
        await c.param.set_param_int("RTL_ALT", 4000)  # C-cast 4000 → 4000
        with gcs(port2) as m:
            assert read_param(m, "RTL_ALT") == (4000.0, INT32)
            # A PX4-style bytewise 2000 (what a PX4 tool sends) sets RTL_ALT to 0, as on the
            # real one.
            bytewise = struct.unpack("<f", struct.pack("<i", 2000))[0]
            m.mav.param_set_send(1, 1, b"RTL_ALT", bytewise, INT32)
            wait_until(lambda: sim.param("RTL_ALT") == 0, 60)
            # set_param_float on the INT32: WRONG_TYPE, yet the value changed.
            with pytest.raises(ParamError) as err:
                await c.param.set_param_float("RTL_ALT", 2000.0)
            assert err.value.result.name == "WRONG_TYPE"
            assert read_param(m, "RTL_ALT") == (2000.0, INT32)
            # set_param_int(RTL_CLIMB_MIN, 40000) wraps to −25536 and reports SUCCESS.
            await c.param.set_param_int("RTL_CLIMB_MIN", 40000)
            assert read_param(m, "RTL_CLIMB_MIN") == (-25536.0, 4)
            # The vehicle itself saturates INT16, checks no range, ignores the type field.
            m.mav.param_set_send(1, 1, b"RTL_CLIMB_MIN", 40000.0, REAL32)
            wait_until(lambda: sim.param("RTL_CLIMB_MIN") == 32767, 60)
            await c.param.set_param_float("RTL_CONE_SLOPE", -3.0)
            assert sim.param("RTL_CONE_SLOPE") == -3.0
            # NaN: no reply, nothing stored.
            mark = sim.mark()
            m.mav.param_set_send(1, 1, b"RTL_ALT", math.nan, INT32)
            sim.wait_for(r"^param_set RTL_ALT nan -> ignored", 60, since=mark)
            assert sim.param("RTL_ALT") == 2000
        params = await c.param.get_all_params()
        assert len(params.int_params) + len(params.float_params) > 250


async def test_lie_hook_reports_success_while_storing_another_value(
    sim_factory: SimFactory,
) -> None:
    sim, port2 = ardu_sim(sim_factory)
    assert sim.send("lie-next-param RTL_ALT").startswith("ok")
    async with mavsdk_client(sim.connect_url) as c:
        await c.param.set_param_int("RTL_ALT", 4000)  # MAVSDK: SUCCESS
        with gcs(port2) as m:
            assert read_param(m, "RTL_ALT") == (1500.0, INT32)  # the truth
        await c.param.set_param_int("RTL_ALT", 4000)  # the hook fires once
        assert sim.param("RTL_ALT") == 4000


async def test_rtl_loit_time_3e9_crashes_the_autopilot(sim_factory: SimFactory) -> None:
    sim, port2 = ardu_sim(sim_factory)
    with gcs(port2) as m:
        m.mav.param_set_send(1, 1, b"RTL_LOIT_TIME", 3e9, INT32)
        sim.wait_for(r"^crashed: floating-point exception setting RTL_LOIT_TIME", 60)
        collect(m, 0.2)
        assert read_param(m, "RTL_LOIT_TIME", timeout_s=1.5) is None
        assert m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.5) is None
    assert sim.state()["crashed"]


# -- flying ----------------------------------------------------------------------------------


async def test_guided_takeoff_offboard_brake_and_arming_rules(sim_factory: SimFactory) -> None:
    sim, _ = ardu_sim(sim_factory)
    async with mavsdk_client(sim.connect_url) as c:
        await c.telemetry.set_rate_position(10)
        await c.action.arm()
        await c.action.set_takeoff_altitude(10)
        await c.action.takeoff()  # MAVSDK: GUIDED, then NAV_TAKEOFF with the altitude
        await c.wait(c.telemetry.position, lambda p: p.relative_altitude_m > 9.7)
        assert sim.state()["mode"] == "GUIDED"
        await c.offboard.set_position_ned(PositionNedYaw(20.0, 0.0, -10.0, 0.0))
        await c.offboard.start()
        wait_until(lambda: sim.state()["n"] > 19.5, 20, what="GUIDED flies the setpoint")
        await c.offboard.stop()  # MAVSDK on ArduPilot: BRAKE
        assert sim.state()["mode"] == "BRAKE"
        await c.action.land()
        await c.wait(c.telemetry.armed, lambda a: not a, 60)
        assert sim.state()["mode"] == "LAND"
        with pytest.raises(ActionError) as err:  # MAVSDK switches to BRAKE first: not armable
            await c.action.arm()
        assert err.value.result.name == "FAILED"
        assert sim.state()["mode"] == "BRAKE"
        sim.wait_for(r"statustext Arm: BRAKE mode not armable", 60)


async def test_rtl_without_gps_is_refused(sim_factory: SimFactory) -> None:
    sim, _ = ardu_sim(sim_factory, start=(50, 0, 20), no_gps=True)
    async with mavsdk_client(sim.connect_url) as c:
        with pytest.raises(ActionError) as err:
            await c.action.return_to_launch()
        assert err.value.result.name == "FAILED"
    sim.wait_for(r"statustext Mode change to RTL failed: requires position", 60)
    assert sim.state()["mode"] == "ALT_HOLD"


async def _fly_rtl(c: Client, sim: SimProcess) -> tuple[float, float]:
    """return_to_launch(); MAVSDK's peak altitude before the landing, and its altitude while
    loitering over home (LOITER_AT_HOME, at the return altitude)."""
    await c.telemetry.set_rate_position(20)
    await c.wait(c.telemetry.position, lambda p: p.relative_altitude_m > 0.5)
    mark = sim.mark()
    await c.action.return_to_launch()
    peak, loiter = -math.inf, []

    def seen(prefix: str) -> bool:
        return any(ln.startswith(prefix) for ln in sim.log_lines()[mark:])

    deadline = time.monotonic() + 60
    while not (seen("phase LAND") or seen("phase DESCEND")):
        assert time.monotonic() < deadline, "never left the loiter over home"
        alt = (await c.telemetry.position()).relative_altitude_m
        peak = max(peak, alt)
        if seen("phase HOLD"):
            loiter.append(alt)
        await asyncio.sleep(0.02)
    assert loiter, "no sample while loitering over home"
    return peak, sorted(loiter)[len(loiter) // 2]


FLIGHTS = [
    ((4, 0, 8), {"RTL_CLIMB_MIN": 100}, "cone"),
    ((300, 0, 20), {"RTL_CLIMB_MIN": 500}, "climb-min"),
    ((120, 0, 30), {}, "above RTL_ALT"),
]


@pytest.mark.parametrize(("start", "params", "case"), FLIGHTS, ids=[f[2] for f in FLIGHTS])
async def test_rtl_flies_the_pure_rules_altitude_and_lands(
    sim_factory: SimFactory, start: tuple[float, float, float], params: dict[str, int], case: str
) -> None:
    sim, _ = ardu_sim(sim_factory, start=start, speedup=20)
    for name, value in params.items():
        sim.send(f"param {name} {value}")
    values = {n: sim.param(n) for n in ArduCopterParams.NAMES_4_6}
    n, e, up = start
    want = target_altitude(math.hypot(n, e), up, ArduCopterParams.from_ardupilot(values))
    async with mavsdk_client(sim.connect_url) as c:
        peak, arrival = await _fly_rtl(c, sim)
        assert arrival == pytest.approx(want.altitude_m, abs=1.0), case
        assert peak == pytest.approx(want.altitude_m, abs=1.0), case
        await c.wait(c.telemetry.armed, lambda a: not a, 60)
    state = sim.state()
    assert (state["mode"], state["phase"], state["landed"]) == ("RTL", "LANDED", True)
    assert state["distance_to_home"] < 1.0


async def test_rtl_alt_final_hovers_at_5_m(sim_factory: SimFactory) -> None:
    sim, _ = ardu_sim(sim_factory, start=(60, 0, 15), speedup=20)
    async with mavsdk_client(sim.connect_url) as c:
        await c.param.set_param_int("RTL_ALT_FINAL", 500)
        await _fly_rtl(c, sim)
        sim.wait_for(r"^phase DESCEND \(FINAL_DESCENT\)", 20)
        await c.wait(c.telemetry.position, lambda p: abs(p.relative_altitude_m - 5.0) < 0.2, 30)
        sim.send("stats")  # let another simulated minute pass: it is still hovering there
        t_end = sim.state()["sim_time"] + 60
        wait_until(lambda: sim.state()["sim_time"] > t_end, 30)
        assert await c.telemetry.armed()
        assert (await c.telemetry.position()).relative_altitude_m == pytest.approx(5.0, abs=0.2)
    state = sim.state()
    assert (state["mode"], state["phase"], state["armed"]) == ("RTL", "DESCEND", True)


async def test_rtl_returns_to_the_nearest_rally_point(sim_factory: SimFactory) -> None:
    from rtlctl.core.returnlogic import offset_deg
    from rtlctl.sim.config import DEFAULT_HOME

    sim, _ = ardu_sim(sim_factory, start=(200, 0, 20))
    lat, lon = offset_deg(DEFAULT_HOME[0], DEFAULT_HOME[1], 150.0, 40.0)
    assert sim.send(f"rally {lat:.7f},{lon:.7f},30,3").startswith("{")
    async with mavsdk_client(sim.connect_url) as c:
        _peak, loiter = await _fly_rtl(c, sim)
        assert loiter == pytest.approx(30.0, abs=1.0)  # the rally point's altitude
        await c.wait(c.telemetry.armed, lambda a: not a, 60)
    sim.wait_for(r"^rtl destination rally point 1", 60)
    state = sim.state()
    assert (state["n"], state["e"]) == (pytest.approx(150, abs=1), pytest.approx(40, abs=1))
