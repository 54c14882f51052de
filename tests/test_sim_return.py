"""The altitude the sim flies during Return is the pure module's return altitude, per release.

The full matrix runs in-process on the autopilot (no sockets, fixed simulated steps); a few real
MAVSDK flights check the same over UDP.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Protocol

import pytest

from rtlctl.core.returnlogic import (
    FW_ALT_ACCEPTANCE_M,
    MC_ALT_ACCEPTANCE_M,
    Phase,
    ReturnParams,
    return_altitude,
)
from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.commands import Command, CommandHandler
from rtlctl.sim.modes import Mode
from tests.conftest import SimFactory, wait_until
from tests.mavsdk_client import mavsdk_client
from tests.sim_inprocess import in_process_px4

NAN = math.nan
RELEASES = ("1.11", "1.13", "1.15", "1.16")
MAV_CMD_DO_SET_MODE = 176


def _fly_return(
    ap: Autopilot, handler: CommandHandler, max_s: float = 400.0
) -> tuple[list[float], float]:
    """Command Return; step until it settles; return (altitudes in RETURN, settled altitude)."""
    result = handler.handle(Command(MAV_CMD_DO_SET_MODE, (1, 4, 5, NAN, NAN, NAN, NAN)))
    assert result == 0
    in_return: list[float] = []
    t = 0.0
    dt = 0.05
    while t < max_s:
        ap.step(dt)
        t += dt
        phase = ap.ret.phase
        if phase is Phase.RETURN:
            in_return.append(ap.alt_above_home_m())
        if phase in (Phase.HOLD, Phase.CIRCLING) and abs(ap.model.state.vu) < 0.01:
            break
    return in_return, ap.alt_above_home_m()


MC_PARAMS = {
    "RTL_RETURN_ALT": 60.0,
    "RTL_DESCEND_ALT": 20.0,
    "RTL_MIN_DIST": 40.0,
    "NAV_ACC_RAD": 2.0,
    "RTL_LAND_DELAY": -1.0,  # hover over home at the end, so the flown altitude can settle
}


@pytest.mark.parametrize("release", RELEASES)
@pytest.mark.parametrize("cone", [0, 45, 90])
@pytest.mark.parametrize(("where", "distance_m"), [("inside_min_dist", 25.0), ("outside", 80.0)])
@pytest.mark.parametrize(("above", "alt_m"), [("below_ret", 10.0), ("above_ret", 70.0)])
def test_mc_return_altitude_matrix(
    release: str, cone: int, where: str, distance_m: float, above: str, alt_m: float
) -> None:
    ap, handler, store, _texts = in_process_px4(
        "mc", release, (distance_m, 0.0, alt_m), RTL_CONE_ANG=cone, **MC_PARAMS
    )
    d = ap.distance_to_home_m()
    expected = return_altitude(
        d, alt_m, ReturnParams.from_px4(store.as_mapping()), ap.cfg.rule
    ).altitude_m
    in_return, settled = _fly_return(ap, handler)
    assert ap.ret.plan is not None
    assert ap.ret.plan.return_alt_m == pytest.approx(expected, abs=1e-6)
    acc = MC_ALT_ACCEPTANCE_M
    assert in_return, "never flew the RETURN leg"
    if expected >= alt_m - acc:  # climbed (or stayed): the whole leg at the return altitude
        assert all(abs(a - expected) <= acc for a in in_return), (expected, in_return[:3])
    else:  # v1.11 inside RTL_MIN_DIST: descends to RTL_DESCEND_ALT on the way
        assert all(expected - acc <= a <= alt_m + acc for a in in_return)
    hold_alt = min(store.get("RTL_DESCEND_ALT"), expected)
    assert settled == pytest.approx(hold_alt, abs=acc)


@pytest.mark.parametrize("release", ["1.11", "1.16"])
@pytest.mark.parametrize("alt_m", [40.0, 120.0])
def test_fw_return_altitude(release: str, alt_m: float) -> None:
    ap, handler, _store, _texts = in_process_px4(
        "fw", release, (500.0, 0.0, alt_m), RTL_RETURN_ALT=80.0, RTL_DESCEND_ALT=200.0
    )
    expected = max(alt_m, 80.0)
    in_return, settled = _fly_return(ap, handler)
    assert ap.ret.plan is not None and ap.ret.plan.return_alt_m == expected
    tail = in_return[len(in_return) // 2 :]
    assert all(abs(a - expected) <= FW_ALT_ACCEPTANCE_M for a in tail)
    assert settled == pytest.approx(expected, abs=FW_ALT_ACCEPTANCE_M)


def test_statustext_wording_per_release() -> None:
    ap, handler, _store, texts = in_process_px4("mc", "1.16", (150.0, 0.0, 19.5),
                                                RTL_RETURN_ALT=45.0)
    _fly_return(ap, handler, max_s=5)
    assert texts[0] == "RTL: start return at 533 m (45 m above destination)"  # as recorded
    ap, handler, _store, texts = in_process_px4("mc", "1.11", (150.0, 0.0, 19.5),
                                                RTL_RETURN_ALT=45.0)
    _fly_return(ap, handler, max_s=5)
    assert texts[0] == "RTL: climb to 533 m (45 m above home)"


@pytest.mark.parametrize(
    ("release", "expected_m"),
    [("1.11", 10.0), ("1.13", 8.0)],  # 8 m out, 3 m up: v1.11 RTL_DESCEND_ALT; v1.13 the cone
)
async def test_mavsdk_flight_flies_the_return_altitude(
    sim_factory: SimFactory, release: str, expected_m: float
) -> None:
    sim = sim_factory(start=(8, 0, 3), px4_version=release, speedup=10)
    async with mavsdk_client(sim.connect_url) as c:
        await c.param.set_param_int("RTL_CONE_ANG", 45)
        await c.param.set_param_float("RTL_MIN_DIST", 10.0)
        await c.param.set_param_float("RTL_DESCEND_ALT", 10.0)
        await c.param.set_param_float("RTL_LAND_DELAY", 0.0)
        await c.action.return_to_launch()
        alts: list[float] = []
        mark = sim.mark()

        def landing() -> bool:
            return any(ln.startswith("phase LAND") for ln in sim.log_lines()[mark:])

        deadline = time.monotonic() + 120
        while not landing():
            assert time.monotonic() < deadline, "the return never reached LAND"
            alt = (await c.telemetry.position()).relative_altitude_m
            if math.isfinite(alt):
                alts.append(alt)
            await asyncio.sleep(0.05)
        wait_until(lambda: not sim.state()["armed"], 60)
    assert max(alts) == pytest.approx(expected_m, abs=MC_ALT_ACCEPTANCE_M)


class Stream(Protocol):
    def __call__(self, from_s: float, to_s: float, rate_hz: float) -> None: ...


def _mode_now(ap: Autopilot) -> Mode:
    """The autopilot's mode read afresh (mypy would keep `ap.mode` narrowed across a step)."""
    return ap.mode


def _offboard_vehicle(
    **params: float,
) -> tuple[Autopilot, CommandHandler, Stream, Command]:
    from rtlctl.sim.offboard import Setpoint, SetpointKind

    ap, handler, _store, _texts = in_process_px4("mc", "1.16", (0.0, 0.0, 10.0), **params)
    hover = Setpoint(SetpointKind.POSITION, 0.0, 0.0, 10.0)

    def stream(from_s: float, to_s: float, rate_hz: float) -> None:
        """Setpoints on the sim's wall clock (set by hand: no real time passes)."""
        t = from_s
        while t <= to_s + 1e-9:
            ap.wall = t
            ap.offboard.record(t, hover)
            ap.step(0.02)
            t += 1.0 / rate_hz

    set_offboard = Command(MAV_CMD_DO_SET_MODE, (1, 6, 0, NAN, NAN, NAN, NAN))
    return ap, handler, stream, set_offboard


def test_offboard_needs_a_second_of_setpoints_faster_than_2_hz() -> None:
    from rtlctl.sim.modes import Mode

    ap, handler, stream, set_offboard = _offboard_vehicle()
    ap.wall = 10.0
    assert handler.handle(set_offboard) == 1  # no setpoints: TEMPORARILY_REJECTED
    stream(10.0, 13.0, rate_hz=1.5)  # too slow: never counts as a stream
    ap.wall = 13.7
    assert handler.handle(set_offboard) == 1 and ap.mode is not Mode.OFFBOARD
    stream(20.0, 20.5, rate_hz=10)  # half a second at 10 Hz: accepted, not yet entered
    assert handler.handle(set_offboard) == 0
    assert _mode_now(ap) is not Mode.OFFBOARD
    stream(20.6, 21.1, rate_hz=10)  # a second of stream: PX4 switches now
    assert _mode_now(ap) is Mode.OFFBOARD


@pytest.mark.parametrize(("action", "mode_name"), [(3, "RETURN"), (4, "LAND"), (5, "HOLD")])
def test_setpoint_loss_applies_com_obl_rc_act_after_com_of_loss_t(
    action: int, mode_name: str
) -> None:
    from rtlctl.sim.modes import Mode

    ap, handler, stream, set_offboard = _offboard_vehicle(
        COM_OBL_RC_ACT=action, COM_OF_LOSS_T=2.0
    )
    stream(0.0, 0.5, rate_hz=10)
    assert handler.handle(set_offboard) == 0
    stream(0.6, 1.5, rate_hz=10)
    assert ap.mode is Mode.OFFBOARD
    last = ap.offboard.last_rx_wall
    assert last is not None
    ap.wall = last + 1.9  # inside COM_OF_LOSS_T: still offboard
    ap.step(0.02)
    assert ap.mode is Mode.OFFBOARD
    ap.wall = last + 2.1
    ap.step(0.02)
    assert ap.mode is Mode[mode_name]
