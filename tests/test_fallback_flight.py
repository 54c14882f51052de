"""The offboard fallback flown for real: MAVSDK 4 over UDP against `rtlctl sim --no-rtl`.

Every assertion reads the sim's own `state` (its positions and sim clock) or `stats` (the
setpoints it received), never rtlctl's idea of them. No timed assertions: speeds and rates are
in bench/fallback.py.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import pytest

from rtlctl.base.errors import LinkLostError, PilotTookOverError, RefusedError
from rtlctl.base.snapshot import VtolState
from rtlctl.core.returnlogic import Phase, Rule
from rtlctl.fallback import fallback_warnings
from rtlctl.flows.planreader import read_values
from rtlctl.vehicle import connect
from tests.conftest import SimFactory, SimProcess, until_snapshot, wait_until
from tests.fallback_support import Recorder, fly_fallback, plan_here, profile_of, ready

pytestmark = pytest.mark.flight
SPEEDUP = 20


def set_sim_params(sim: SimProcess, **params: float) -> None:
    for name, value in params.items():
        reply = sim.send(f"param {name} {value:g}")
        assert reply.startswith(("ok", "param")), reply


def cruise_samples(samples: list[dict[str, Any]], home_margin_m: float) -> list[dict[str, Any]]:
    """The cruise leg: in Offboard, moving, and clear of the climb and of home."""
    return [
        s for s in samples
        if s["mode"] == "OFFBOARD" and s["ground_speed"] > 2.0
        and s["distance_to_home"] > home_margin_m
    ]


# -- mc: lands at home, flies the plan ---------------------------------------------------------


@pytest.mark.parametrize(
    ("cone", "start", "ret", "intended"),
    [
        # the seed page's rule, worked by hand (RTL_DESCEND_ALT 10, RTL_MIN_DIST 10: the quad's
        # boot values), not by returnlogic: that is what the fallback is checked against
        (45, (60, 40, 12), 30, 30.0),  # 72 m out, below the cone → RTL_RETURN_ALT
        (0, (40, -30, 8), 25, 25.0),  # no cone → RTL_RETURN_ALT
        (90, (50, 20, 18), 30, 18.0),  # cone 90: the current altitude
        (25, (7, 5, 4), 30, 10.0),  # 8.6 m out, inside RTL_MIN_DIST → RTL_DESCEND_ALT
        (65, (80, 0, 40), 30, 40.0),  # above RTL_RETURN_ALT: stays where it is
    ],
)
def test_mc_falls_back_and_lands_at_home_at_the_intended_altitude(
    sim_factory: SimFactory, cone: int, start: tuple[float, float, float],
    ret: float, intended: float,
) -> None:
    d0 = math.hypot(start[0], start[1])
    # an 8.6 m return has a 3.6 m leg home: slow enough that the sampler sees it on a busy machine
    sim = sim_factory(vehicle="mc", start=start, no_rtl=True, speedup=SPEEDUP if d0 > 15 else 4)
    set_sim_params(sim, RTL_CONE_ANG=cone, RTL_RETURN_ALT=ret, RTL_LAND_DELAY=0.5)
    rec = Recorder(sim, period_s=0.02)
    rec.start()
    try:
        result, plan, _fb = asyncio.run(fly_fallback(sim.connect_url))
    finally:
        rec.stop()
    assert plan.return_alt_m == pytest.approx(intended, abs=0.05)
    final = sim.state()
    assert result.ending == "landed" and final["landed"]
    assert final["distance_to_home"] <= plan.params.acc_rad_m + 1.0
    flying = [s for s in rec.samples if s["mode"] == "OFFBOARD"]
    # it reaches the return altitude over the start, before heading home ...
    assert any(abs(s["up"] - intended) <= 1.0 and s["distance_to_home"] >= d0 - 2.0
               for s in flying), "never at the return altitude over the start"
    # ... and flies the whole way home at it (the 8.6 m case included)
    leg = [s for s in flying
           if plan.params.acc_rad_m + 1.5 < s["distance_to_home"] < d0 - 1.5]
    assert leg, "no samples on the way home"
    for s in leg:
        assert abs(s["up"] - intended) <= 1.0, (s, intended)
    assert max(s["up"] for s in rec.samples) <= max(intended, start[2]) + 1.0


# -- fw: circles home ----------------------------------------------------------------------------


def test_fw_falls_back_and_circles_home(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="fw", start=(500, 0, 60), no_rtl=True, speedup=SPEEDUP)
    set_sim_params(sim, RTL_RETURN_ALT=80, RTL_DESCEND_ALT=70, RTL_LAND_DELAY=-1)
    rec = Recorder(sim)
    rec.start()
    events: list[str] = []
    try:
        result, plan, _fb = asyncio.run(
            fly_fallback(sim.connect_url, events=events, stop_when_holding_s=60.0)
        )
    finally:
        rec.stop()
    assert result.ending == "circling"
    assert any("circling home" in e for e in events)
    circling = [s for s in rec.samples if s["mode"] == "OFFBOARD"][-15:]
    radius = plan.params.loiter_radius_m
    for s in circling:
        assert abs(s["distance_to_home"] - radius) < 0.25 * radius, s
        assert abs(s["up"] - plan.hold_alt_m) <= 10.0
    assert sim.state()["mode"] == "AUTO.LOITER"


# -- vtol: returns in FW, transitions, lands -------------------------------------------------------


def test_vtol_in_fw_returns_transitions_and_lands(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="vtol", start=(400, 0, 60), no_rtl=True, speedup=SPEEDUP)
    set_sim_params(sim, RTL_RETURN_ALT=60, RTL_DESCEND_ALT=30)
    events: list[str] = []

    async def go() -> tuple[Any, Any]:
        async with connect(sim.connect_url, timeout_s=10) as vehicle:
            await ready(vehicle)
            await vehicle.transition_to_fixedwing()
            deadline = time.monotonic() + 60  # generous: a loaded machine runs the sim late
            while vehicle.snapshot().vtol_state is not VtolState.FW:
                assert time.monotonic() < deadline, "never reached FW"
                await asyncio.sleep(0.05)
            setup = await plan_here(vehicle, Rule.SEED)
            plan = setup.plan
            assert plan.fixed_wing_return and Phase.TRANSITION in plan.phases
            return await setup.fly(vehicle, on_event=events.append).run(), plan

    result, plan = asyncio.run(go())
    final = sim.state()
    assert result.ending == "landed" and final["landed"] and final["vtol_state"] == "MC"
    assert "FALLBACK: transition to multicopter" in events
    assert final["distance_to_home"] <= plan.params.acc_rad_m + 1.0
    assert any("cmd MAV_CMD_DO_VTOL_TRANSITION" in line for line in sim.log_lines())


# -- same start, params and rule: native Return and the fallback ---------------------------------


def test_native_return_and_fallback_fly_the_same_profile(
    sim_factory: SimFactory,
) -> None:
    start = (90, -40, 10)
    params = dict(RTL_RETURN_ALT=35, RTL_DESCEND_ALT=12, RTL_LAND_DELAY=0, RTL_CONE_ANG=45)
    native = sim_factory(vehicle="mc", start=start, speedup=10)
    offb = sim_factory(vehicle="mc", start=start, no_rtl=True, speedup=10)
    for s in (native, offb):
        set_sim_params(s, **params)

    async def native_return() -> None:
        async with connect(native.connect_url, timeout_s=10) as vehicle:
            await ready(vehicle)
            await vehicle.return_to_launch()
            await until_snapshot(vehicle, lambda s: s.landed_state.value == "ON_GROUND", 120,
                                 "native touchdown")

    rec_n, rec_f = Recorder(native), Recorder(offb)
    rec_n.start()
    try:
        asyncio.run(native_return())
        wait_until(lambda: native.state()["landed"], 30, what="native touchdown")
    finally:
        rec_n.stop()
    rec_f.start()
    try:
        _result, _plan, _fb = asyncio.run(fly_fallback(offb.connect_url, rule=Rule.PX4_1_16))
    finally:
        rec_f.stop()
    pn = profile_of(rec_n.samples, "AUTO.RTL")
    pf = profile_of(rec_f.samples, "OFFBOARD|AUTO.LAND")
    assert pn.final["landed"] and pf.final["landed"]
    assert abs(pn.peak_alt_m - pf.peak_alt_m) <= 1.0, (pn.peak_alt_m, pf.peak_alt_m)
    assert abs(pn.path_length_m - pf.path_length_m) <= 0.05 * pn.path_length_m, (
        pn.path_length_m, pf.path_length_m)
    assert abs(pn.duration_s - pf.duration_s) <= 0.15 * pn.duration_s, (
        pn.duration_s, pf.duration_s)


# -- safety --------------------------------------------------------------------------------------


@pytest.mark.parametrize("override", [1, 2])
def test_stick_takeover_stops_streaming_at_once(
    sim_factory: SimFactory, override: int
) -> None:
    """bit0 (default 1): the sim ignores sticks in Offboard, rtlctl sees RC and hands over;
    bit1 (2): the sim switches to Position itself. Either way: no setpoints after, exit 5."""
    sim = sim_factory(vehicle="mc", start=(120, 0, 20), no_rtl=True, speedup=5)
    set_sim_params(sim, COM_RC_OVERRIDE=override, RTL_RETURN_ALT=30)
    marks: dict[str, Any] = {}

    def on_event(text: str) -> None:
        if text.startswith("FALLBACK: return at") and "count" not in marks:
            marks["reply"] = sim.send("sticks")
            marks["count"] = sim.stats()["offboard"]["count"]

    with pytest.raises(PilotTookOverError) as info:
        asyncio.run(fly_fallback(sim.connect_url, events=None, on_event=on_event))
    assert info.value.exit_code == 5 and "pilot has control" in info.value.message
    after_error = sim.stats()["offboard"]["count"]
    time.sleep(4.0)  # longer than MAVSDK's own 3.5 s re-send after leaving Offboard
    later = sim.stats()["offboard"]
    assert later["count"] == after_error, "setpoints kept arriving after the takeover"
    assert "count" in marks, marks
    assert later["count"] - marks["count"] <= 2  # at most what was already in flight
    assert sim.state()["mode"] == "POSCTL"


def test_link_cut_the_vehicle_applies_its_loss_action_and_rtlctl_reports_it(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory(vehicle="mc", start=(150, 0, 20), no_rtl=True, speedup=5)
    set_sim_params(sim, COM_OBL_RC_ACT=5, RTL_RETURN_ALT=30)  # Hold

    def on_event(text: str) -> None:
        if text.startswith("FALLBACK: return at"):
            sim.send("cut-link 4")

    with pytest.raises(LinkLostError) as info:
        asyncio.run(fly_fallback(sim.connect_url, on_event=on_event))
    assert info.value.exit_code == 7
    assert "holds where it is" in info.value.message and "HOLD" in info.value.message
    sim.wait_for(r"offboard lost -> AUTO.LOITER", 60)


def test_lossy_link_still_lands_at_home(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(60, 30, 15), no_rtl=True, speedup=SPEEDUP, loss=0.2)
    result, plan, _fb = asyncio.run(fly_fallback(sim.connect_url))
    final = sim.state()
    assert result.ending == "landed" and final["landed"]
    assert final["distance_to_home"] <= plan.params.acc_rad_m + 1.0


def test_refuses_on_the_ground_and_sends_nothing(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", no_rtl=True, speedup=SPEEDUP)

    async def go() -> None:
        async with connect(sim.connect_url, timeout_s=10) as vehicle:
            await vehicle.wait_for_telemetry(5)
            setup = await plan_here(vehicle, Rule.SEED)
            await setup.fly(vehicle).run()

    with pytest.raises(RefusedError) as info:
        asyncio.run(go())
    assert info.value.exit_code == 4 and "on the ground" in info.value.message
    assert sim.stats()["offboard"]["count"] == 0


def test_hold_forever_until_ctrl_c_then_hold(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(30, 0, 12), no_rtl=True, speedup=SPEEDUP)
    set_sim_params(sim, RTL_LAND_DELAY=-1, RTL_RETURN_ALT=20, RTL_DESCEND_ALT=10)
    events: list[str] = []

    async def go() -> Any:
        async with connect(sim.connect_url, timeout_s=10) as vehicle:
            await ready(vehicle)
            fb = (await plan_here(vehicle, Rule.SEED)).fly(vehicle, on_event=events.append)
            task = asyncio.create_task(fb.run())
            while fb.phase is not Phase.HOLD:
                assert not task.done(), task
                await asyncio.sleep(0.05)
            await asyncio.sleep(1.0)
            task.cancel()  # what Ctrl-C does to the CLI's task
            return await task

    result = asyncio.run(go())
    assert result.ending == "holding"
    assert any("Ctrl-C" in e and "Hold" in e for e in events)
    state = sim.state()
    assert state["mode"] == "AUTO.LOITER" and not state["landed"]
    assert state["distance_to_home"] < 2.5


def test_critical_battery_goes_straight_to_landing(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(150, 0, 20), no_rtl=True, speedup=SPEEDUP)
    events: list[str] = []

    def on_event(text: str) -> None:
        events.append(text)
        if text.startswith("FALLBACK: return at"):
            sim.send("battery-critical")

    result, _plan, _fb = asyncio.run(fly_fallback(sim.connect_url, on_event=on_event))
    assert result.ending == "landed" and result.critical_battery
    assert any("critical battery" in e for e in events)
    assert sim.state()["landed"]


def test_fallback_warnings_from_the_values_return_reads(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory(vehicle="mc", start=(10, 0, 10), no_rtl=True, speedup=SPEEDUP)
    set_sim_params(sim, COM_OBL_RC_ACT=7, COM_OF_LOSS_T=2)

    async def go() -> list[str]:
        async with connect(sim.connect_url, timeout_s=10) as vehicle:
            return fallback_warnings(await read_values(vehicle))

    lines = asyncio.run(go())
    assert lines[0].startswith("DANGER") and "DISARMS" in lines[0] and "2 s" in lines[0]


def test_a_fallback_landing_leaves_the_vehicle_in_hold(
    sim_factory: SimFactory,
) -> None:
    """PX4 1.16 stays in OFFBOARD once disarmed after an offboard landing (the sim does the
    same); PX4's own Return ends in Hold, so the fallback switches to Hold after touchdown."""
    sim = sim_factory(vehicle="mc", start=(40, 0, 10), no_rtl=True, speedup=SPEEDUP)
    assert sim.send("no-land") == "ok no-land"  # rtlctl descends to touchdown itself
    events: list[str] = []
    result, _plan, _fb = asyncio.run(fly_fallback(sim.connect_url, events=events))
    assert result.ending == "landed"
    assert any("no Land here" in e for e in events), events
    assert any("the vehicle is in Hold" in e for e in events), events
    state = sim.state()
    assert state["landed"] and not state["armed"] and state["mode"] == "AUTO.LOITER", state
    lines = sim.log_lines()
    after = lines[max(i for i, ln in enumerate(lines) if ln.startswith("disarmed")):]
    # the sim stayed in OFFBOARD at the disarm: the Hold is rtlctl's command, sent after it
    assert any(ln.startswith("cmd MAV_CMD_DO_SET_MODE") and "ACCEPTED" in ln for ln in after), after
    assert any(ln.startswith("mode AUTO.LOITER") for ln in after), after
