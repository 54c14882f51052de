"""The fleet supervisor's plain parts: sysid-tagged output, the combined exit code."""

from __future__ import annotations

import asyncio
import io
import json

from rtlctl.base.errors import ExitCode
from rtlctl.flows.fleetwatch import (
    CURRENT_SYSID,
    TaggedStream,
    VehicleResult,
    fleet_code,
    refusal_message,
    summary_lines,
    tag_line,
)


def test_json_lines_gain_sysid_first_and_text_lines_a_prefix() -> None:
    line = tag_line('{"event": "phase", "phase": "RETURN"}', 3)
    assert list(json.loads(line)) == ["sysid", "event", "phase"] and json.loads(line)["sysid"] == 3
    assert tag_line("[  1.0 s] phase RETURN", 12) == "sysid 12: [  1.0 s] phase RETURN"
    assert tag_line("{not json", 2) == "sysid 2: {not json"


async def test_each_vehicle_task_tags_its_own_lines() -> None:
    real = io.StringIO()
    stream = TaggedStream(real)

    async def vehicle(sysid: int) -> None:
        CURRENT_SYSID.set(sysid)
        stream.write("half a ")  # partial lines are kept per vehicle
        await asyncio.sleep(0)
        stream.write(f"line from {sysid}\n")

    await asyncio.gather(vehicle(1), vehicle(2))
    stream.write("the supervisor's own line\n")
    assert sorted(real.getvalue().splitlines()) == [
        "sysid 1: half a line from 1", "sysid 2: half a line from 2",
        "the supervisor's own line"]


async def test_a_sink_takes_the_vehicles_lines_on_a_live_screen() -> None:
    seen: list[str] = []
    real = io.StringIO()
    stream = TaggedStream(real, seen.append)

    async def vehicle() -> None:
        CURRENT_SYSID.set(4)
        stream.write("rtlctl: the pilot took over\n")

    await asyncio.gather(vehicle())
    assert seen == ["sysid 4: rtlctl: the pilot took over"] and real.getvalue() == ""


def test_exit_code_is_the_most_serious_and_skipped_vehicles_do_not_count() -> None:
    ok = VehicleResult(1, ExitCode.OK, "landed")
    assert fleet_code([ok, VehicleResult(2, ExitCode.OK, "holding")]) is ExitCode.OK
    mixed = [ok, VehicleResult(2, ExitCode.PILOT_TOOK_OVER, "pilot"),
             VehicleResult(3, ExitCode.LINK_LOST, "link"), VehicleResult(4, ExitCode.TIMEOUT, "t")]
    assert fleet_code(mixed) is ExitCode.LINK_LOST
    skipped = [ok, VehicleResult(5, ExitCode.REFUSED, "skipped: on the ground", skipped=True)]
    assert fleet_code(skipped) is ExitCode.OK
    lines = summary_lines(skipped, ExitCode.OK)
    assert lines[-1] == ("fleet: 1 of 1 vehicles ended as configured (exit 0); skipped (not "
                         "ready): sysid 5")


def test_refusal_names_every_vehicle_that_cannot_return() -> None:
    text = refusal_message({3: "the vehicle is disarmed", 1: "no home"}, 5)
    assert text.startswith("Return not sent to any of the 5 vehicles: 2 cannot return")
    assert text.index("sysid 1") < text.index("sysid 3") and "--skip-unready" in text
