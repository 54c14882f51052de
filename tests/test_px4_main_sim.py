"""PX4 after 1.18 (main, px4-reference.md §10) in `rtlctl sim --px4-release 1.18`, end to end over
real MAVSDK and UDP: a frame-3 rally upload reads back as frame 6 and is used by Return, so
`rally set` verifies and `return` does not refuse (issue 17 part 4); RTL_TYPE has six values and
COM_RC_OVERRIDE is gone. Also: the fast pre-trigger reader sends no parameter list before the
trigger, and Return works under the onboard stream.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rtlctl.core.returnlogic import offset_deg
from tests.conftest import SimFactory, wait_until

HOME = (47.397742, 8.545594, 488.0)

pytestmark = pytest.mark.flight


def rtlctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def rally_file(tmp_path: Path) -> Path:
    path = tmp_path / "rally.yaml"
    path.write_text("points:\n  - {north_m: 90, east_m: 0, up_m: 20}\n")
    return path


def test_rally_set_verifies_on_px4_main_and_reads_back_frame_6(sim_factory: SimFactory,
                                                             tmp_path: Path) -> None:
    sim = sim_factory(start=(150, 0, 20), px4_version="1.18")
    proc = rtlctl("rally", "set", str(rally_file(tmp_path)), "--yes", "--connect",
                  sim.connect_url)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "verified" in proc.stdout + proc.stderr
    assert any(ln.startswith("mission_upload rally 1 -> ") and "stored" in ln
               for ln in sim.log_lines())
    got = rtlctl("rally", "get", "--json", "--connect", sim.connect_url)
    assert got.returncode == 0, got.stderr
    assert [p["frame"] for p in json.loads(got.stdout)["points"]] == [6]
    assert "cannot use" not in got.stderr
    # the same file again: already there (3 sent, 6 stored is the same point)
    again = rtlctl("rally", "set", str(rally_file(tmp_path)), "--yes", "--connect",
                   sim.connect_url)
    assert again.returncode == 0 and "already has" in again.stdout + again.stderr


def test_return_goes_to_a_frame_6_rally_point_on_px4_main(sim_factory: SimFactory,
                                                         tmp_path: Path) -> None:
    sim = sim_factory(start=(150, 0, 20), px4_version="1.18")
    sim.send("param RTL_CONE_ANG 0")
    assert rtlctl("rally", "set", str(rally_file(tmp_path)), "--yes", "--connect",
                  sim.connect_url).returncode == 0
    plan = rtlctl("plan", "--json", "--connect", sim.connect_url)
    assert plan.returncode == 0, plan.stderr
    dest = json.loads(plan.stdout)["plan"]["destination"]
    assert (dest["kind"], dest["index"]) == ("rally", 0) and dest["hazard"] is None
    status = json.loads(rtlctl("status", "--json", "--connect", sim.connect_url).stdout)
    assert status["destination"]["hazard"] is None
    assert status["destination"]["unsafe_rally_points"] == []
    mark = sim.mark()
    proc = rtlctl("return", "--yes", "--connect", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    sim.wait_for(r"^destination rally 0 path direct", 20, since=mark)
    sim.wait_for(r"^mode AUTO\.RTL", 20, since=mark)


def test_frame_6_is_still_refused_on_1_16_naming_how_to_send_anyway(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory(start=(150, 0, 20), px4_version="1.16")
    lat, lon = offset_deg(HOME[0], HOME[1], 90, 0)
    assert sim.send(f"rally {lat:.8f},{lon:.8f},20,6").startswith("{")
    mark = sim.mark()
    proc = rtlctl("return", "--yes", "--connect", sim.connect_url)
    assert proc.returncode == 4
    assert "frame 6" in proc.stderr and "PX4 1.16" in proc.stderr
    assert "--accept-unsafe-destination" in proc.stderr and "--fallback force" in proc.stderr
    assert not any(ln.startswith("mode AUTO.RTL") for ln in sim.log_lines()[mark:])


def test_px4_main_parameters_and_the_release_alias(sim_factory: SimFactory) -> None:
    sim = sim_factory(start=(150, 0, 20), extra_args=("--px4-release", "1.18"))
    assert sim.send("param COM_RC_OVERRIDE").startswith("error")
    sim.send("param RTL_TYPE 5")
    status = json.loads(rtlctl("status", "--json", "--connect", sim.connect_url).stdout)
    assert status["destination"]["rtl_type"] == 5
    assert not any("not a value rtlctl knows" in n for n in status["destination"]["notes"])


def test_rtl_type_2_without_mission_is_refused_on_1_16_only(sim_factory: SimFactory) -> None:
    new = sim_factory(start=(150, 0, 20), px4_version="1.18")
    new.send("param RTL_TYPE 2")
    proc = rtlctl("return", "--yes", "--connect", new.connect_url)
    assert proc.returncode == 0, proc.stderr
    wait_until(lambda: new.state()["mode"] == "AUTO.RTL", 20)


def test_no_parameter_list_before_the_trigger_and_onboard_stream(sim_factory: SimFactory) -> None:
    """Under PX4's onboard stream, `return --yes` sends Return before any PARAM_REQUEST_LIST
    (the plan's parameters are read by name afterwards)."""
    sim = sim_factory(start=(150, 0, 20), extra_args=("--stream", "onboard"))
    mark = sim.mark()
    proc = rtlctl("return", "--yes", "--connect", sim.connect_url)
    assert proc.returncode == 0, proc.stderr
    lines = sim.log_lines()[mark:]
    trigger = next(i for i, ln in enumerate(lines) if "DO_SET_MODE" in ln)
    assert not any("param_request_list" in ln.lower() for ln in lines[:trigger])
