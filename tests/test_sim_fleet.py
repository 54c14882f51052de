"""`rtlctl sim --fleet N`: independent vehicles in one process, addressed by `@ID` lines."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rtlctl.sim.config import SimConfig
from rtlctl.sim.fleet import FleetSimulator, vehicle_configs
from tests.ports import free_udp_port

REPO = Path(__file__).resolve().parents[1]


def test_control_lines_reach_the_vehicle_they_name() -> None:
    lines: list[str] = []
    cfgs = vehicle_configs(SimConfig(gcs_ports=(free_udp_port(),), speedup=10), 3)
    with FleetSimulator(cfgs, log=lines.append) as fleet:
        assert fleet.control("@2 battery 42").startswith("ok")
        states = json.loads(fleet.control("@* state"))
        assert [states[k]["battery"] for k in ("1", "2", "3")] == [100.0, 42.0, 100.0]
        homes = {(s["home"]["lat"], s["home"]["lon"]) for s in states.values()}
        assert len(homes) == 3  # each vehicle its own home
        assert json.loads(fleet.control("state"))["battery"] == 100.0  # no prefix: the first
        assert fleet.control("@9 state").startswith("error no vehicle '9'")
        assert fleet.control("@x state").startswith("error")
        replies = json.loads(fleet.control("@* battery 55"))
        assert all(r.startswith("ok") for r in replies.values()) and len(replies) == 3
    assert lines[0].startswith("rtlctl sim: fleet of 3 ") and "sysids 1-3" in lines[0]
    assert "@1 mode AUTO.LOITER" in lines and "@3 mode AUTO.LOITER" in lines


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--fleet", "0"], "--fleet 0: expected 1..250"),
        (["--fleet", "3", "--spread", "grid:4"], "--spread 'grid:4'"),
        (["--start", "1,0,5", "--start", "2,0,5"], "needs --fleet N"),
        (["--fleet", "2", "--sysid", "255"], "would pass 255"),
        (["--fleet", "2", "--params-file", "p.json"], "--params-file works with one vehicle"),
    ],
)
def test_bad_fleet_options_are_one_line_exit_2(args: list[str], message: str) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "sim", "--gcs-port", str(free_udp_port()), *args],
        capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL, cwd=str(REPO),
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_the_boot_clock_never_repeats_even_at_a_crawl() -> None:
    """At --speedup 0.001 simulated time stands still between sends; time_boot_ms must not
    (a repeated one is how rtlctl tells two sources on one system id)."""
    from rtlctl.sim import Simulator

    sim = Simulator(SimConfig(gcs_ports=(free_udp_port(),), speedup=0.001, log=lambda _l: None))
    stamps: list[int] = []
    for _ in range(5):
        sim.builder.new_tick()
        attitude = sim.builder.build(30)  # ATTITUDE
        assert attitude is not None
        stamps.append(attitude.time_boot_ms)
        sim.builder.build(33)  # GLOBAL_POSITION_INT in the same tick: same stamp
    assert stamps == sorted(set(stamps)) and len(stamps) == 5


def _message_with_target(cls: Any, target: int) -> Any:
    """Any pymavlink message class, zero fields but target_system."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    args: list[Any] = []
    for name in cls.fieldnames:
        if name == "target_system":
            args.append(target)
        elif types[name] == "char":
            args.append(b"")
        elif lengths[name]:
            args.append([0] * lengths[name])
        else:
            args.append(0)
    return cls(*args)


def test_the_header_peek_agrees_with_the_parser() -> None:
    """A fleet vehicle skips datagrams for other system ids by their header; for every message
    type with a target_system the peek must say exactly what a full parse would."""
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from pymavlink.dialects.v20 import common as mavlink

    from rtlctl.sim.link import addressed_elsewhere

    classes = sorted(
        (c for c in mavlink.mavlink_map.values() if "target_system" in c.fieldnames),
        key=lambda c: c.id,
    )
    assert len(classes) > 40
    encoder = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)

    @settings(max_examples=300, deadline=None)
    @given(st.sampled_from(classes), st.integers(0, 255), st.integers(1, 255))
    def check(cls: Any, target: int, own: int) -> None:
        buf = bytes(_message_with_target(cls, target).pack(encoder))
        assert addressed_elsewhere(buf, own) == (target not in (0, own)), cls.__name__

    check()


def test_a_crashed_vehicle_goes_quiet_and_the_others_carry_on() -> None:
    from tests.conftest import wait_until

    cfgs = vehicle_configs(SimConfig(gcs_ports=(free_udp_port(),), autopilot="ardupilot",
                                     log=lambda _l: None), 2)
    with FleetSimulator(cfgs, log=lambda _l: None) as fleet:
        first, second = fleet.vehicles
        first.crash("test")

        def sent(sysid: int) -> int:
            return sum(json.loads(fleet.control(f"@{sysid} stats"))["sent"].values())

        def a_pass_of_the_loop() -> None:  # vehicle 2 sent more: the loop went round since
            base = sent(2)
            wait_until(lambda: sent(2) > base, 60, what="vehicle 2 still streaming")

        a_pass_of_the_loop()  # what vehicle 1 was sending when it crashed is out
        sent_first = json.loads(fleet.control("@1 stats"))["sent"]
        a_pass_of_the_loop()
        assert json.loads(fleet.control("@1 stats"))["sent"] == sent_first
    assert second.crashed is None
