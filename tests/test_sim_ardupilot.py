"""`rtlctl sim --autopilot ardupilot` in-process: the parameter store's C-cast rules and RTL
flights against the pure rule (`rtlctl.core.arducopter_rtl`), without sockets, in simulated time.
The same behaviour through MAVSDK over UDP is in test_sim_ardupilot_mavsdk.py."""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtlctl.core.arducopter_rtl import ArduCopterParams, target_altitude
from rtlctl.core.returnlogic import Phase
from rtlctl.sim.ardupilot.autopilot import ArduCopterAutopilot
from rtlctl.sim.ardupilot.commands import ArduCommandHandler
from rtlctl.sim.ardupilot.modes import CopterMode
from rtlctl.sim.ardupilot.params import AP_PARAMS, ApType, ArduParamStore, Crash, c_cast
from rtlctl.sim.commands import ACCEPTED, FAILED, Command
from rtlctl.sim.config import SimConfig
from rtlctl.sim.params import SetOutcome

NAN = math.nan
DO_SET_MODE = 176
ARM = 400
INT32, REAL32 = 6, 9


def _bytewise(value: int) -> float:
    """How PX4 (and MAVSDK on PX4) puts an INT32 in the float field."""
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


# -- parameters -------------------------------------------------------------------------------


def test_defaults_and_types_of_the_return_parameters() -> None:
    store = ArduParamStore()
    want = {"RTL_ALT": (ApType.INT32, 1500), "RTL_ALT_FINAL": (ApType.INT16, 0),
            "RTL_CLIMB_MIN": (ApType.INT16, 0), "RTL_CONE_SLOPE": (ApType.FLOAT, 3.0),
            "RTL_LOIT_TIME": (ApType.INT32, 5000), "RTL_SPEED": (ApType.INT16, 0),
            "RTL_ALT_TYPE": (ApType.INT8, 0), "WPNAV_SPEED": (ApType.FLOAT, 1000),
            "LAND_SPEED": (ApType.INT16, 50)}
    for name, (ptype, value) in want.items():
        assert (store.ap_type(name), store.get(name)) == (ptype, value), name
    assert len(store) == len(AP_PARAMS) > 250
    assert "MPC_XY_CRUISE" not in store  # the flight model's alias is not a parameter
    assert store.get("MPC_XY_CRUISE") == 10.0


@pytest.mark.parametrize(
    ("name", "raw", "mav_type", "stored"),
    [
        ("RTL_ALT", 4000.0, INT32, 4000),  # C-cast: the value itself
        ("RTL_ALT", _bytewise(2000), INT32, 0),  # PX4-style bytewise 2000 → 0, as on the real one
        ("RTL_ALT", 2500.0, REAL32, 2500),  # the type field is ignored
        ("RTL_ALT", -5.0, INT32, -5),  # no range checks
        ("RTL_ALT", 1234.98, INT32, 1234),  # +0.01 then truncated
        ("RTL_ALT", 1234.99, INT32, 1235),
        ("RTL_CLIMB_MIN", 40000.0, INT32, 32767),  # INT16 saturates
        ("RTL_CLIMB_MIN", -40000.0, INT32, -32768),
        ("RTL_ALT_TYPE", 300.0, INT32, 127),  # INT8 saturates
        ("RTL_CONE_SLOPE", -3.0, REAL32, -3.0),
        ("RTL_CONE_SLOPE", 0.1, REAL32, struct.unpack("<f", struct.pack("<f", 0.1))[0]),
        ("RTL_LOIT_TIME", 2147483520.0, INT32, 2147483520),  # the largest float32 below 2^31
    ],
)
def test_param_set_c_cast(name: str, raw: float, mav_type: int, stored: float) -> None:
    store = ArduParamStore()
    outcome, echo = store.set_from_mavlink(name, raw, mav_type)
    assert outcome is SetOutcome.STORED
    assert store.get(name) == stored == echo
    wire, wire_type = store.wire_value(name)
    assert wire == stored and wire_type == int(store.ap_type(name))


@pytest.mark.parametrize("raw", [3e9, 2**31, 2147483647.0, 1e12])
def test_int32_at_or_above_2_31_crashes_like_the_sitl(raw: float) -> None:
    store = ArduParamStore()
    outcome, _ = store.set_from_mavlink("RTL_LOIT_TIME", raw, INT32)
    assert outcome is SetOutcome.CRASHED
    assert store.crash_reason is not None and "RTL_LOIT_TIME" in store.crash_reason
    assert store.get("RTL_LOIT_TIME") == 5000


def test_nan_inf_and_unknown_names_get_no_reply() -> None:
    store = ArduParamStore()
    for raw in (NAN, math.inf, -math.inf):
        assert store.set_from_mavlink("RTL_ALT", raw, INT32)[0] is SetOutcome.DROPPED
    assert store.set_from_mavlink("RTL_RETURN_ALT", 40.0, REAL32)[0] is SetOutcome.UNKNOWN
    assert store.get("RTL_ALT") == 1500


def test_lie_hook_echoes_the_request_and_keeps_another_value() -> None:
    store = ArduParamStore()
    store.lie_next("RTL_ALT", None)
    assert store.set_from_mavlink("RTL_CLIMB_MIN", 100.0, INT32) == (SetOutcome.STORED, 100.0)
    assert store.set_from_mavlink("RTL_ALT", 4000.0, INT32) == (SetOutcome.LIED, 4000.0)
    assert store.get("RTL_ALT") == 1500
    store.lie_next(None, 1234)
    assert store.set_from_mavlink("RTL_ALT", 4000.0, INT32) == (SetOutcome.LIED, 4000.0)
    assert store.get("RTL_ALT") == 1234
    assert store.set_from_mavlink("RTL_ALT", 4000.0, INT32) == (SetOutcome.STORED, 4000.0)


@given(raw=st.floats(allow_nan=False, allow_infinity=False, width=32),
       ptype=st.sampled_from([ApType.INT8, ApType.INT16, ApType.INT32]))
def test_c_cast_is_an_integer_in_range_or_a_crash(raw: float, ptype: ApType) -> None:
    try:
        v = c_cast(raw, ptype)
    except Crash:
        assert ptype is ApType.INT32 and raw >= 2.0**31 - 64
        return
    low, high = ptype.bounds
    assert v == int(v) and low <= v <= high
    if low + 1 < raw < high - 1:
        assert abs(v - raw) < 1.0


# -- modes and RTL in simulated time ----------------------------------------------------------


def _vehicle(start: tuple[float, float, float] | None, *, no_gps: bool = False,
             no_rtl: bool = False, params: Mapping[str, float] | None = None,
             ) -> tuple[ArduCopterAutopilot, ArduCommandHandler, list[str]]:
    cfg = SimConfig(autopilot="ardupilot", start=start, no_gps=no_gps, no_rtl=no_rtl)
    store = ArduParamStore()
    for name, value in (params or {}).items():
        store.set(name, value)
    texts: list[str] = []
    ap = ArduCopterAutopilot(cfg, store, log=lambda _l: None,
                             say=lambda text, _sev: texts.append(text))
    handler = ArduCommandHandler(ap, send_message=lambda _m: True,
                                 set_interval=lambda _m, _i: True)
    return ap, handler, texts


def _mode(handler: ArduCommandHandler, number: int) -> int:
    return handler.handle(Command(DO_SET_MODE, (1, number, NAN, NAN, NAN, NAN, NAN)))


def _arm(handler: ArduCommandHandler) -> int:
    return handler.handle(Command(ARM, (1, NAN, NAN, NAN, NAN, NAN, NAN)))


def _fly_rtl(ap: ArduCopterAutopilot, handler: ArduCommandHandler, max_s: float = 600.0
             ) -> tuple[float, float, list[Phase]]:
    """RTL until landed or hovering at the end; returns (peak altitude before the loiter,
    altitude on arrival over home, phases seen)."""
    assert _mode(handler, 6) == ACCEPTED
    peak, arrival, phases = -math.inf, math.nan, [ap.ret.phase]
    t, dt = 0.0, 0.05
    while t < max_s:
        ap.step(dt)
        t += dt
        phase = ap.ret.phase
        if phase is not phases[-1]:
            phases.append(phase)
            if phase is Phase.HOLD:
                arrival = ap.alt_above_home_m()
        if phase in (Phase.CLIMB, Phase.RETURN):
            peak = max(peak, ap.alt_above_home_m())
        if not ap.armed:
            break
        if phase is Phase.DESCEND and abs(ap.model.state.vu) < 0.01 and ap.ret.plan is not None \
                and abs(ap.alt_above_home_m() - ap.ret.plan.hold_alt_m) < 0.2:
            break
    return peak, arrival, phases


# (start north, east, up), parameters, the branch it exercises
STARTS = [
    ((150, 0, 20), {"RTL_ALT": 3000}, "RTL_ALT"),
    ((150, 0, 40), {}, "above RTL_ALT"),
    ((4, 0, 8), {"RTL_CLIMB_MIN": 100}, "cone (the SITL's 12.06 m case)"),
    ((2, 2, 5), {}, "cone"),
    ((1, 0, 3), {"RTL_CLIMB_MIN": 200}, "climb-min inside the cone"),
    ((300, 0, 20), {"RTL_CLIMB_MIN": 500}, "climb-min above RTL_ALT"),
    ((3, 0, 2), {"RTL_CONE_SLOPE": 0.4}, "cone off below 0.5"),
    ((5, 3, 4), {}, "outside the cone: RTL_ALT"),
    ((60, 0, 10), {"RTL_ALT": 4000, "FENCE_ENABLE": 1, "FENCE_ALT_MAX": 25}, "altitude fence"),
    ((80, 0, 12), {"RTL_ALT": 0}, "RTL_ALT 0: current altitude"),
]


@pytest.mark.parametrize(("start", "params", "case"), STARTS, ids=[s[2] for s in STARTS])
def test_rtl_flies_the_pure_rules_altitude_and_lands(
    start: tuple[float, float, float], params: dict[str, float], case: str
) -> None:
    ap, handler, _texts = _vehicle(start, params=params)
    rule = ArduCopterParams.from_ardupilot(ap.params.snapshot())
    n, e, up = start
    want = target_altitude(math.hypot(n, e), up, rule).altitude_m
    peak, arrival, phases = _fly_rtl(ap, handler)
    assert ap.ret.plan is not None and ap.ret.plan.return_alt_m == pytest.approx(want)
    assert arrival == pytest.approx(want, abs=1.0), case
    assert peak == pytest.approx(want, abs=1.0), case
    assert phases[-2:] == [Phase.LAND, Phase.LANDED] and Phase.HOLD in phases
    assert not ap.armed and ap.copter_mode is CopterMode.RTL  # disarmed, still in RTL
    assert ap.planar_distance_to_home_m() < 1.0


def test_rtl_goes_to_the_nearest_rally_point_and_lands_there() -> None:
    from rtlctl.base.waypoints import RallyPoint
    from rtlctl.core.returnlogic import offset_deg

    ap, handler, _ = _vehicle((200, 0, 20))
    lat, lon = offset_deg(ap.lat0, ap.lon0, 150.0, 40.0)
    ap.missions.set_rally((RallyPoint(lat, lon, 30.0),))
    _peak, arrival, phases = _fly_rtl(ap, handler)
    assert ap.ret.destination is not None and ap.ret.destination.rally_index == 0
    assert arrival == pytest.approx(30.0, abs=1.0)  # the rally point's altitude, above RTL_ALT
    assert phases[-1] is Phase.LANDED
    s = ap.model.state
    assert math.hypot(s.n - 150.0, s.e - 40.0) < 1.0


def test_rtl_alt_final_hovers_there_for_ever() -> None:
    ap, handler, _ = _vehicle((80, 0, 20), params={"RTL_ALT_FINAL": 500})
    _peak, arrival, phases = _fly_rtl(ap, handler)
    assert arrival == pytest.approx(20.0, abs=1.0)
    assert phases[-1] is Phase.DESCEND
    for _ in range(2000):  # another 100 s: still there
        ap.step(0.05)
    assert ap.armed and ap.ret.phase is Phase.DESCEND
    assert ap.alt_above_home_m() == pytest.approx(5.0, abs=0.2)


def test_mode_rules() -> None:
    ap, handler, texts = _vehicle(None)
    assert ap.copter_mode is CopterMode.STABILIZE
    assert _mode(handler, 6) == ACCEPTED  # RTL on the ground, disarmed: accepted, nothing moves
    assert ap.ret.phase is Phase.IDLE
    assert _arm(handler) == FAILED and texts[-1] == "Arm: RTL mode not armable"
    assert _mode(handler, 17) == ACCEPTED
    assert _arm(handler) == FAILED and texts[-1] == "Arm: BRAKE mode not armable"
    assert _mode(handler, 4) == ACCEPTED and _arm(handler) == ACCEPTED
    assert _mode(handler, 42) == FAILED and texts[-1] == "No such mode 42"


def test_rtl_without_position_is_refused() -> None:
    ap, handler, texts = _vehicle((50, 0, 20), no_gps=True)
    assert ap.copter_mode is CopterMode.ALT_HOLD
    assert _mode(handler, 6) == FAILED
    assert texts[-1] == "Mode change to RTL failed: requires position"
    assert _mode(handler, 9) == ACCEPTED  # LAND needs no position


def test_built_without_rtl() -> None:
    ap, handler, texts = _vehicle((50, 0, 20), no_rtl=True)
    assert _mode(handler, 6) == FAILED and texts[-1] == "No such mode 6"
    assert ap.copter_mode is CopterMode.LOITER


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--autopilot", "apm"], "--autopilot 'apm': expected one of px4, ardupilot"),
        (["--autopilot", "ardupilot", "--vehicle", "fw"], "use --vehicle mc, not fw"),
    ],
)
def test_bad_autopilot_options_are_exit_2_with_one_line(args: list[str], says: str) -> None:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "rtlctl", "sim", *args], capture_output=True,
                          text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], done.stderr


def test_guided_velocity_target_times_out_after_guid_timeout() -> None:
    from rtlctl.sim.offboard import Setpoint, SetpointKind

    ap, handler, _ = _vehicle((0, 0, 10))
    assert _mode(handler, 4) == ACCEPTED
    ap.wall = 1.0
    ap.offboard.record(ap.wall, Setpoint(SetpointKind.VELOCITY, ve=2.0))
    for _ in range(100):  # 2 s of wall time (and sim time), no new target
        ap.wall += 0.02
        ap.step(0.02)
    assert ap.model.state.ve == pytest.approx(2.0, abs=0.05)
    for _ in range(100):  # past GUID_TIMEOUT (3 s): it stops where it is
        ap.wall += 0.02
        ap.step(0.02)
    for _ in range(200):
        ap.step(0.02)
    assert abs(ap.model.state.ve) < 0.05
    stopped_e = ap.model.state.e
    ap.wall += 0.02
    ap.offboard.record(ap.wall, Setpoint(SetpointKind.POSITION, 0.0, stopped_e + 10, 15.0))
    for _ in range(1000):
        ap.step(0.02)
    s = ap.model.state
    assert (s.e, s.up) == pytest.approx((stopped_e + 10, 15.0), abs=0.2)


def test_guided_relative_altitude_is_above_home() -> None:
    ap, _handler, _ = _vehicle(None)
    ap.home.up = 3.0  # home 3 m above the estimator origin
    assert ap.relative_alt_up(10.0) == 13.0
