"""The adapter against a pymavlink PX4 stand-in, through the real MAVSDK 4 over UDP 127.0.0.1."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Iterator
from typing import Any

import pytest

from rtlctl.base.errors import ExitCode, NoVehicleError, RefusedError, UsageError
from rtlctl.base.paramcodec import ParamType
from rtlctl.base.snapshot import FlightMode, LandedState
from rtlctl.vehicle import UnknownParamError, Vehicle, connect
from rtlctl.vehicle.actions import CommandRefusedError
from rtlctl.vehicle.params import ParamWrongTypeError
from tests.conftest import until_snapshot
from tests.fake_px4 import DEFAULT_PARAMS, FakePx4, fake_px4, free_udp_port

MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_NAV_LAND = 21
MAV_CMD_COMPONENT_ARM_DISARM = 400


@pytest.fixture
def port() -> int:
    return free_udp_port()


@pytest.fixture
def fake(port: int) -> Iterator[FakePx4]:
    with fake_px4(port, mav_type=22) as f:
        yield f


@pytest.fixture
async def vehicle(fake: FakePx4) -> AsyncIterator[Vehicle]:
    async with connect(f"udpin://127.0.0.1:{fake.gcs_port}", timeout_s=10) as v:
        yield v


async def test_info_identifies_a_px4_vtol_1_16(vehicle: Vehicle) -> None:
    info = await vehicle.info()
    assert (info.vehicle_type, info.autopilot, info.release) == ("vtol", "PX4", "1.16.0")
    assert info.flight_sw_version == 0x011000FF
    assert info.sysid == 1 and info.mav_type == 22


async def test_snapshot_has_the_latest_values(vehicle: Vehicle) -> None:
    assert await vehicle.wait_for_telemetry(5.0)
    snap = vehicle.snapshot()
    assert snap.connected and not snap.armed
    assert snap.flight_mode is FlightMode.HOLD
    assert snap.position is not None and snap.home is not None
    assert snap.home.lat_deg == pytest.approx(47.397742)
    assert snap.alt_rel_m == pytest.approx(10.0)
    assert snap.battery_percent == pytest.approx(87.0)
    assert (snap.gps_fix_type, snap.satellites) == (3, 12)
    assert snap.landed_state is LandedState.IN_AIR and snap.in_air
    assert snap.heartbeat_age_s is not None and snap.heartbeat_age_s < 3.0
    assert snap.link_loss_percent is not None


async def test_snapshots_iterator_and_mode_follow_heartbeat(
    vehicle: Vehicle, fake: FakePx4
) -> None:
    await vehicle.set_position_mode()
    await until_snapshot(vehicle, lambda s: s.flight_mode is FlightMode.POSCTL, 10, "POSCTL")
    assert any(c == MAV_CMD_DO_SET_MODE and p[1] == 3.0 for c, p in list(fake.commands))


async def test_status_texts_arrive_in_order(vehicle: Vehicle, fake: FakePx4) -> None:
    texts = vehicle.status_texts()
    reader = asyncio.ensure_future(texts.__anext__())
    await asyncio.sleep(0)  # one turn of the loop: the reader's queue is in place (no timing)
    fake.say("RTL: climb to 30 m")
    assert await asyncio.wait_for(reader, 10) == "RTL: climb to 30 m"
    fake.say("RTL: return at 30 m")
    assert await asyncio.wait_for(texts.__anext__(), 10) == "RTL: return at 30 m"
    await texts.aclose()


async def test_params_typed_read_write(vehicle: Vehicle, fake: FakePx4) -> None:
    cone = await vehicle.get_param("RTL_CONE_ANG")
    assert (cone.value, cone.type) == (45, "INT32") and isinstance(cone.value, int)
    ret = await vehicle.get_param("RTL_RETURN_ALT")
    assert (ret.value, ret.type) == (30.0, "FLOAT")
    await vehicle.set_param("RTL_RETURN_ALT", 45.1, ParamType.FLOAT)
    assert (await vehicle.get_param("RTL_RETURN_ALT", ParamType.FLOAT)).value == 45.1  # shown short
    await vehicle.set_param("RTL_CONE_ANG", 25, ParamType.INT32)
    assert fake.params["RTL_CONE_ANG"] == (25, "INT32")
    everything = await vehicle.get_all_params()
    assert set(everything) == set(DEFAULT_PARAMS)
    assert everything["RTL_CONE_ANG"].type == "INT32"


async def test_param_errors_are_distinct_one_liners(vehicle: Vehicle) -> None:
    with pytest.raises(ParamWrongTypeError) as wrong:
        await vehicle.set_param("RTL_CONE_ANG", 45.0, ParamType.FLOAT)
    assert "INT32" in wrong.value.message and wrong.value.exit_code == ExitCode.USAGE
    with pytest.raises(UsageError, match="1-16 characters"):
        await vehicle.get_param("RTL_NAME_FAR_TOO_LONG")
    with pytest.raises(UnknownParamError) as unknown:
        await vehicle.get_param("RTL_NO_SUCH")
    assert "no parameter RTL_NO_SUCH" in unknown.value.message


async def test_read_params_reports_the_ones_the_autopilot_lacks(port: int) -> None:
    params = {k: v for k, v in DEFAULT_PARAMS.items() if k != "RTL_LOITER_RAD"}
    with fake_px4(port, params=params):
        async with connect(f"udpin://127.0.0.1:{port}", 10) as vehicle:
            values, missing = await vehicle.read_params(("RTL_RETURN_ALT", "RTL_LOITER_RAD"))
    assert missing == ["RTL_LOITER_RAD"]
    assert values["RTL_RETURN_ALT"].value == 30.0


@pytest.mark.parametrize(
    ("command", "mav_result", "result_name", "call"),
    [
        (MAV_CMD_DO_SET_MODE, MAV_RESULT_UNSUPPORTED, "UNSUPPORTED", "return_to_launch"),
        (MAV_CMD_DO_SET_MODE, MAV_RESULT_DENIED, "COMMAND_DENIED", "hold"),
        (MAV_CMD_NAV_LAND, MAV_RESULT_TEMPORARILY_REJECTED, "COMMAND_DENIED", "land"),
        (MAV_CMD_COMPONENT_ARM_DISARM, MAV_RESULT_DENIED, "COMMAND_DENIED", "arm"),
        (MAV_CMD_DO_SET_MODE, MAV_RESULT_UNSUPPORTED, "UNSUPPORTED", "set_position_mode"),
    ],
)
async def test_refusals_map_to_refused_error(
    port: int, command: int, mav_result: int, result_name: str, call: str
) -> None:
    with fake_px4(port, command_results={command: mav_result}):
        async with connect(f"udpin://127.0.0.1:{port}", 10) as vehicle:
            with pytest.raises(CommandRefusedError) as err:
                await getattr(vehicle, call)()
    assert err.value.result == result_name
    assert err.value.exit_code == ExitCode.REFUSED
    assert result_name in err.value.message and "\n" not in err.value.message


def _given(params: list[float]) -> dict[int, float]:
    """The parameters a command set (param1 = index 1 ... z = 7); NaN means "not set"."""
    return {i + 1: v for i, v in enumerate(params) if not math.isnan(v)}


async def test_accepted_actions_send_px4_the_right_command(
    vehicle: Vehicle, fake: FakePx4
) -> None:
    """Each action is exactly one command, with the numbers PX4 reads (px4-reference.md)."""
    await vehicle.wait_for_telemetry(5.0)
    here = vehicle.snapshot().position
    assert here is not None
    expected: list[tuple[str, tuple[Any, ...], int, dict[int, float]]] = [
        ("arm", (), 400, {1: 1.0}),  # COMPONENT_ARM_DISARM, arm
        ("takeoff", (), 22, {}),  # NAV_TAKEOFF at MIS_TAKEOFF_ALT
        # NAV_TAKEOFF to home + 5 m AMSL, over where it is (param5/6 = lat/lon, 7 = alt)
        ("takeoff", (5.0,), 22, {1: 0.0, 2: 0.0, 3: 0.0, 4: 0.0, 5: here.lat_deg,
                                 6: here.lon_deg, 7: 488.0 + 5.0}),
        # DO_REPOSITION (COMMAND_INT: x/y in degE7), param2 1 = switch to the reposition mode
        ("goto", (47.398, 8.546, 500.0), 192, {2: 1.0, 5: 473980000, 6: 85460000, 7: 500.0}),
        ("hold", (), 176, {1: 1.0, 2: 4.0, 3: 3.0}),  # DO_SET_MODE AUTO.LOITER
        ("return_to_launch", (), 176, {1: 1.0, 2: 4.0, 3: 5.0}),  # DO_SET_MODE AUTO.RTL
        ("land", (), 21, {}),  # NAV_LAND
        ("transition_to_fixedwing", (), 3000, {1: 4.0}),  # DO_VTOL_TRANSITION to FW
        ("transition_to_multicopter", (), 3000, {1: 3.0}),  # ... to MC
        ("disarm", (), 400, {1: 0.0}),
    ]
    for name, args, command, params in expected:
        before = len(fake.commands)
        await getattr(vehicle, name)(*args)
        # REQUEST_MESSAGE / SET_MESSAGE_INTERVAL are reads (connecting asks for the HEARTBEAT
        # and a PX4's clock messages; an answer may still be on its way): not the action's.
        sent = [(c, p) for c, p in list(fake.commands)[before:] if c not in (511, 512)]
        assert [c for c, _ in sent] == [command], (name, sent)
        got = _given(sent[0][1])
        assert got.keys() == params.keys(), (name, got)
        for i, want in params.items():
            assert got[i] == pytest.approx(want, abs=1e-4), (name, i, got)


async def test_no_vehicle_is_exit_3_naming_the_url(port: int) -> None:
    url = f"udpin://127.0.0.1:{port}"
    with pytest.raises(NoVehicleError) as err:
        async with connect(url, timeout_s=0.5):
            pass
    assert url in err.value.message and "--connect" in err.value.message
    assert err.value.exit_code == ExitCode.NO_VEHICLE


async def test_bad_url_never_opens_anything() -> None:
    with pytest.raises(UsageError, match=r"udpin://127\.0\.0\.1:14540"):
        async with connect("udpin://:14540", timeout_s=0.5):
            pass


async def test_refused_error_is_a_refused_error() -> None:
    assert issubclass(CommandRefusedError, RefusedError)
