"""End-to-end flights: the real MAVSDK 4.1 over UDP against `rtlctl sim` (sped up)."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from typing import TypeVar

import pytest
from mavsdk.asyncio.plugins.action import ActionError
from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import Position

from rtlctl.core.returnlogic import haversine_m, offset_deg
from rtlctl.sim.config import DEFAULT_HOME
from tests.conftest import SimFactory, SimProcess, wait_until
from tests.mavsdk_client import Client, mavsdk_client

HOME_LAT, HOME_LON, HOME_ALT = DEFAULT_HOME
T = TypeVar("T")


def _dist_home(c_pos: Position) -> float:
    return haversine_m(c_pos.latitude_deg, c_pos.longitude_deg, HOME_LAT, HOME_LON)


async def _mode(c: Client, name: str, timeout_s: float = 20.0) -> None:
    await c.wait(c.telemetry.flight_mode, lambda m: m.name == name, timeout_s)


async def test_return_on_ground_is_accepted_and_does_nothing(sim: SimProcess) -> None:
    async with mavsdk_client(sim.connect_url) as c:
        await c.action.return_to_launch()
        await _mode(c, "RETURN_TO_LAUNCH")
        assert not await c.telemetry.armed()
    state = sim.state()
    assert state["mode"] == "AUTO.RTL"
    assert state["phase"] == "IDLE"
    assert state["landed"] and not state["armed"] and state["up"] == 0.0
    sim.wait_for(r"^cmd MAV_CMD_DO_SET_MODE from 245/190 -> ACCEPTED")


async def test_mc_takeoff_goto_300m_return_lands_at_home(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", speedup=25)
    async with mavsdk_client(sim.connect_url) as c:
        await c.wait(c.telemetry.home, lambda h: abs(h.latitude_deg) > 1)
        await c.action.arm()
        await c.action.takeoff()
        await c.wait(c.telemetry.in_air, bool)
        await _mode(c, "HOLD")
        lat, lon = offset_deg(HOME_LAT, HOME_LON, 300.0, 0.0)
        await c.action.goto_location(lat, lon, HOME_ALT + 15.0, 0.0)
        await c.wait(c.telemetry.position, lambda p: _dist_home(p) > 299.0, 60)
        await c.action.return_to_launch()
        await _mode(c, "RETURN_TO_LAUNCH")
        await c.wait(c.telemetry.armed, lambda a: not a, 60)
        pos = await c.telemetry.position()
        assert _dist_home(pos) < 1.0
        assert abs(pos.relative_altitude_m) < 0.2
    lines = sim.log_lines()
    phases = [ln.split()[1] for ln in lines if ln.startswith("phase ")]
    assert phases[:4] == ["CLIMB", "RETURN", "LAND", "LANDED"]  # quad: RTL_LAND_DELAY 0
    assert "statustext RTL: start return at 518 m (30 m above destination)" in lines
    assert "statustext Disarmed by landing" in lines


async def test_fw_circles_home_at_loiter_radius(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="fw", start=(400, 0, 50), speedup=20)
    async with mavsdk_client(sim.connect_url) as c:
        await c.param.set_param_float("RTL_RETURN_ALT", 60.0)
        await c.action.return_to_launch()
        mark = sim.mark()
        sim.wait_for(r"^phase CIRCLING", 30, since=mark)
        sim.wait_for(r"^statustext RTL: completed, loitering", 60, since=mark)
        # let it settle on the circle (simulated ~30 s), then sample a full turn
        first = sim.state()["sim_time"]
        wait_until(lambda: sim.state()["sim_time"] > first + 30, 20)
        radii, alts = [], []
        start = sim.state()["sim_time"]
        while sim.state()["sim_time"] < start + 40:
            pos = await c.telemetry.position()
            radii.append(_dist_home(pos))
            alts.append(pos.relative_altitude_m)
            await asyncio.sleep(0.05)
        assert len(radii) > 10
        assert min(radii) > 72.0 and max(radii) < 88.0, (min(radii), max(radii))
        assert all(abs(a - 60.0) < 10.0 for a in alts)  # NAV_FW_ALT_RAD
        assert (await c.telemetry.flight_mode()).name == "RETURN_TO_LAUNCH"
        assert await c.telemetry.armed()


async def test_vtol_returns_in_fw_transitions_and_lands(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="vtol", start=(300, 0, 40), speedup=20)
    async with mavsdk_client(sim.connect_url) as c:
        await c.param.set_param_float("RTL_RETURN_ALT", 45.0)
        # MAVSDK learns that transitions are possible from EXTENDED_SYS_STATE's vtol_state
        await c.wait(c.telemetry.vtol_state, lambda v: v.name == "MC")
        for _ in range(20):
            try:
                await c.action.transition_to_fixedwing()
                break
            except ActionError as exc:
                if exc.result.name != "VTOL_TRANSITION_SUPPORT_UNKNOWN":
                    raise
                await asyncio.sleep(0.1)
        wait_until(lambda: sim.state()["vtol_state"] == "FW", 20)
        await c.wait(c.telemetry.armed, bool)  # MAVSDK's cache fills at the next HEARTBEAT
        await c.action.return_to_launch()
        await c.wait(c.telemetry.armed, lambda a: not a, 90)
        pos = await c.telemetry.position()
        assert _dist_home(pos) < 2.0, "\n".join(sim.log_lines())
    lines = sim.log_lines()
    events = [ln for ln in lines if ln.startswith(("phase ", "vtol transition"))]
    i_return = events.index("phase RETURN")
    i_trans = events.index("phase TRANSITION")
    assert i_return < i_trans < events.index("vtol transition MC") < events.index("phase LAND")
    assert "vtol transition FW" in events[:i_return]


async def test_no_rtl_answers_unsupported(sim_factory: SimFactory) -> None:
    sim = sim_factory(start=(50, 0, 20), no_rtl=True)
    async with mavsdk_client(sim.connect_url) as c:
        with pytest.raises(ActionError) as err:
            await c.action.return_to_launch()
        assert err.value.result.name == "UNSUPPORTED"
        await c.action.hold()  # all else works
    assert sim.state()["mode"] == "AUTO.LOITER"
    assert not any(ln == "mode AUTO.RTL" for ln in sim.log_lines())
    sim.wait_for(r"^cmd MAV_CMD_DO_SET_MODE from 245/190 -> UNSUPPORTED")


async def test_offboard_position_moves_vehicle_and_loss_applies_com_obl_rc_act(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory(start=(0, 0, 10), speedup=10)
    async with mavsdk_client(sim.connect_url) as c:
        await c.offboard.set_position_ned(PositionNedYaw(20.0, 0.0, -10.0, 0.0))
        await c.offboard.start()
        await _mode(c, "OFFBOARD")
        wait_until(lambda: sim.state()["n"] > 19.0, 30, what="vehicle at 20 m north")
        mark = sim.mark()
        c.offboard.destroy()  # stop streaming without asking for another mode
        sim.wait_for(r"^offboard lost -> POSCTL", 60, since=mark)  # COM_OBL_RC_ACT 0
        await _mode(c, "POSCTL")
    every = sim.stats()
    stats = every["offboard"]
    received = every["links"][0]["received"]
    # the sim measures every setpoint it got: as many as its link counted, in sane statistics
    assert stats["count"] == received["SET_POSITION_TARGET_LOCAL_NED"] > 20
    assert 0 < stats["interval_p50_ms"] <= stats["interval_p99_ms"] <= stats["interval_max_ms"]


async def test_offboard_global_and_velocity_setpoints(sim_factory: SimFactory) -> None:
    sim = sim_factory(start=(0, 0, 10), speedup=10)
    async with mavsdk_client(sim.connect_url) as c:
        lat, lon = offset_deg(HOME_LAT, HOME_LON, 0.0, 15.0)
        await c.offboard.set_position_global(
            PositionGlobalYaw(lat, lon, HOME_ALT + 12.0, 0.0, PositionGlobalYaw.AltitudeType.AMSL)
        )
        await c.offboard.start()
        await _mode(c, "OFFBOARD")
        wait_until(lambda: sim.state()["e"] > 14.0 and abs(sim.state()["up"] - 12) < 0.5, 30)
        await c.offboard.set_velocity_ned(VelocityNedYaw(-2.0, 0.0, 0.0, 0.0))
        before = sim.state()["n"]
        wait_until(lambda: sim.state()["n"] < before - 5.0, 30, what="moving south")
        await c.offboard.stop()  # MAVSDK: back to Hold
        await _mode(c, "HOLD")


async def test_loss_30_percent_params_still_succeed(sim_factory: SimFactory) -> None:
    sim = sim_factory(loss=0.3, seed=7)

    async def retry(op: Callable[[], Awaitable[T]]) -> T:
        last: Exception | None = None
        for _ in range(4):
            try:
                return await op()
            except Exception as exc:  # ParamError TIMEOUT under loss
                last = exc
        raise AssertionError(f"failed 4×5 tries: {last!r}")

    async with mavsdk_client(sim.connect_url, timeout_s=20) as c:
        all_params = await retry(c.param.get_all_params)
        assert len(all_params.int_params) + len(all_params.float_params) >= 50
        await retry(lambda: c.param.set_param_float("RTL_RETURN_ALT", 42.0))
        await retry(lambda: c.param.set_param_int("RTL_CONE_ANG", 25))
        assert await retry(lambda: c.param.get_param_float("RTL_RETURN_ALT")) == 42.0
        assert await retry(lambda: c.param.get_param_int("RTL_CONE_ANG")) == 25
    assert sim.param("RTL_RETURN_ALT") == 42.0
    assert sim.stats()["links"][0]["dropped_out"] > 0


async def test_two_ground_stations_both_see_and_command(sim_factory: SimFactory) -> None:
    from tests.ports import free_udp_port

    ports = [free_udp_port(), free_udp_port()]
    sim = sim_factory(start=(30, 0, 15), gcs_ports=ports)
    async with mavsdk_client(f"udpin://127.0.0.1:{ports[0]}") as a, mavsdk_client(
        f"udpin://127.0.0.1:{ports[1]}"
    ) as b:
        for c in (a, b):
            await c.wait(c.telemetry.position, lambda p: _dist_home(p) > 25)
        await a.action.return_to_launch()
        await _mode(b, "RETURN_TO_LAUNCH")
        await b.action.hold()
        await _mode(a, "HOLD")
    links = sim.stats()["links"]
    assert [ln["gcs_port"] for ln in links] == ports
    for ln in links:
        assert ln["received"].get("COMMAND_LONG", 0) >= 1
        assert ln["sent"]["GLOBAL_POSITION_INT"] > 5
    # both see the same stream, and the last command (b's Hold) is what the vehicle does
    hb = [ln["sent"]["HEARTBEAT"] for ln in links]
    assert abs(hb[0] - hb[1]) <= 1, hb
    assert sim.state()["mode"] == "AUTO.LOITER"


def test_vtol_mode_fw_spawns_a_vtol_flying_as_a_plane(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="vtol", start=(300, 0, 40), speedup=10,
                      extra_args=("--vtol-mode", "fw"))
    state = sim.state()
    assert state["vtol_state"] == "FW" and state["armed"] and not state["landed"]
    assert state["ground_speed"] > 8.0  # at trim airspeed, not hovering
    assert wait_until(lambda: sim.state()["vtol_state"] == "FW" and sim.state()["up"] > 30, 60)


@pytest.mark.parametrize("args", [
    ("--vehicle", "mc", "--start", "300,0,40", "--vtol-mode", "fw"),
    ("--vehicle", "vtol", "--vtol-mode", "fw"),  # on the ground: not flying as anything
    ("--vehicle", "vtol", "--start", "300,0,40", "--vtol-mode", "plane"),
])
def test_vtol_mode_fw_needs_an_airborne_vtol(args: tuple[str, ...]) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "rtlctl", "sim", *args, "--gcs-port", "9"],
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "--vtol-mode" in proc.stderr
    assert "Traceback" not in proc.stderr
