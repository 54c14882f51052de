"""The sim's stream tables against PX4 main's SITL (measured, docs/sitl.md): `--stream onboard`
(API link), `--stream normal` (the SITL's GCS link), and the named choice that an unasked
ground-station port gets the light stream. Synthetic clocks, no timing."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from rtlctl.sim import SimConfig, Simulator
from rtlctl.sim.onboard import NORMAL_RATES_HZ, ONBOARD_RATES_HZ, resolve_stream
from rtlctl.sim.telemetry import DEFAULT_RATES_HZ, MAX_CATCH_UP, StreamSchedule

pytestmark = pytest.mark.timeout(60)


def sent_in_one_second(rates: dict[int, float], pass_s: float) -> dict[int, int]:
    """Messages the schedule releases over one synthetic second of passes `pass_s` apart."""
    sched = StreamSchedule(0.0)
    sched.use_rates(rates, 0.0)
    counts: dict[int, int] = {}
    steps = round(1.0 / pass_s)
    for i in range(steps + 1):  # passes at 0 .. 1 s inclusive
        for mid, n in sched.due(i * pass_s + 1e-9):
            counts[mid] = counts.get(mid, 0) + n
    return counts


@pytest.mark.parametrize("pass_s", [0.01, 0.02, 0.05])
def test_attitude_at_100_hz_whatever_the_loop_pass(pass_s: float) -> None:
    """PX4 main's API link sends ATTITUDE 99/s; a 20 ms loop pass must not cap it at 50."""
    counts = sent_in_one_second(ONBOARD_RATES_HZ, pass_s)
    assert abs(counts[M.MAVLINK_MSG_ID_ATTITUDE] - 100) <= 1
    assert abs(counts[M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE] - 5) <= 1


def test_a_stall_is_not_made_up_beyond_the_catch_up_limit() -> None:
    sched = StreamSchedule(0.0)
    sched.use_rates(ONBOARD_RATES_HZ, 0.0)
    sched.due(0.0)
    burst = dict(sched.due(2.0))  # two seconds late
    assert burst[M.MAVLINK_MSG_ID_ATTITUDE] == MAX_CATCH_UP


def test_the_normal_stream_is_the_sitl_gcs_links_and_the_others_are_off() -> None:
    total = sum(NORMAL_RATES_HZ.values())
    assert 330 <= total <= 400  # PX4 main SITL's GCS link: about 370 messages/s at rest
    counts = sent_in_one_second(NORMAL_RATES_HZ, 0.02)
    assert M.MAVLINK_MSG_ID_ODOMETRY not in counts and M.MAVLINK_MSG_ID_TIMESYNC not in counts
    assert abs(counts[M.MAVLINK_MSG_ID_ATTITUDE] - 50) <= 1


def test_unasked_gcs_ports_get_the_light_stream_a_named_choice() -> None:
    """Many sims of the fast suite share two cores: unasked, a GCS port gets ~44 msg/s."""
    assert resolve_stream(None, (14550,), 14540) == "light"
    assert resolve_stream(None, (14540,), 14540) == "onboard"
    assert resolve_stream("normal", (14540,), 14540) == "normal"
    assert sum(DEFAULT_RATES_HZ.values()) < 60


def test_several_to_a_pass_each_carry_their_own_timestamp() -> None:
    """A repeated time_boot_ms is how rtlctl tells a second source: never send one twice."""
    sim = Simulator(SimConfig(gcs_ports=(free_port(),), stream="onboard", log=lambda _s: None,
                              px4_version="1.18"))
    b = sim.builder
    b.new_tick()
    first = b.build(M.MAVLINK_MSG_ID_ATTITUDE)
    b.forget(M.MAVLINK_MSG_ID_ATTITUDE)
    second = b.build(M.MAVLINK_MSG_ID_ATTITUDE)
    assert first is not None and second is not None
    assert second.time_boot_ms > first.time_boot_ms
    for mid in ONBOARD_RATES_HZ:  # every message of the table has a builder
        assert b.known(mid), mid


def free_port() -> int:
    from tests.ports import free_udp_port

    return free_udp_port()
