"""`rtlctl rally set|get|clear` on ArduCopter (AP_Rally): behind the autopilot gate, and only
what AP_Rally stores exactly is sent — whole metres above home (MissionItemProtocol_Rally
truncates MISSION_ITEM_INT.z to an int16 of metres and refuses frame 0 with UNSUPPORTED_FRAME)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rtlctl.base.errors import ExitCode, UnsupportedAutopilotError, UsageError
from rtlctl.base.waypoints import Frame, RallyPoint
from rtlctl.core.autopilots import ARDUPILOT, PX4, Command
from rtlctl.rally.validate import check_whole_metres_above_home
from tests.conftest import SimFactory

REPO = Path(__file__).resolve().parent.parent
RALLY_COMMANDS = (Command.RALLY_SET, Command.RALLY_GET, Command.RALLY_CLEAR)


def rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_rally_is_gated_per_autopilot_and_vehicle_type() -> None:
    for command in RALLY_COMMANDS:
        assert ARDUPILOT.supports("mc", command) and PX4.supports("mc", command)
        assert not ARDUPILOT.supports("fw", command)  # ArduPlane: refused (exit 9)
    assert ARDUPILOT.rally_whole_m_above_home and not PX4.rally_whole_m_above_home


def test_whole_metres_above_home_pass_and_the_rest_is_refused_before_sending() -> None:
    fine = [RallyPoint(47.0, 8.0, 25.0, Frame.GLOBAL_RELATIVE_ALT),
            RallyPoint(47.0, 8.0, -3.0, Frame.GLOBAL_RELATIVE_ALT_INT)]
    check_whole_metres_above_home(fine, ("a", "b"), "ArduCopter 4.6.3")
    with pytest.raises(UsageError, match=r"p1: 25.4 m above home .* use 25 or 26"):
        check_whole_metres_above_home([RallyPoint(47.0, 8.0, 25.4)], ("p1",), "ArduCopter")
    with pytest.raises(UsageError, match="32767"):
        check_whole_metres_above_home([RallyPoint(47.0, 8.0, 40_000.0)], (), "ArduCopter")
    with pytest.raises(UnsupportedAutopilotError, match="above home only") as exc:
        check_whole_metres_above_home([RallyPoint(47.0, 8.0, 520.0, Frame.GLOBAL)], (),
                                      "ArduCopter")
    assert exc.value.exit_code == ExitCode.UNSUPPORTED and int(exc.value.exit_code) == 9


@pytest.mark.flight
def test_rally_on_the_ardupilot_sim_sends_only_what_ap_rally_stores_exactly(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim = sim_factory(autopilot="ardupilot", speedup=10)
    fractional = tmp_path / "frac.yaml"
    fractional.write_text("points:\n  - {north_m: 120, east_m: 40, up_m: 25.4}\n")
    amsl = tmp_path / "amsl.yaml"
    amsl.write_text("points:\n  - {lat_deg: 47.3987, lon_deg: 8.5456, alt_m: 520, "
                    "frame: amsl}\n")
    for path, code, words in ((fractional, 2, "whole metres"), (amsl, 9, "above home only")):
        result = rtlctl("rally", "set", str(path), "--yes", "--connect", sim.connect_url)
        assert result.returncode == code, result.stdout + result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "ArduCopter 4.6.3" in lines[0], lines
        assert "Traceback" not in result.stderr
    got = rtlctl("rally", "get", "--json", "--connect", sim.connect_url)
    assert got.returncode == 0, got.stderr
    assert json.loads(got.stdout)["points"] == []  # nothing was sent
    whole = tmp_path / "whole.yaml"
    whole.write_text("points:\n  - {north_m: 120, east_m: 40, up_m: 25}\n")
    result = rtlctl("rally", "set", str(whole), "--yes", "--connect", sim.connect_url)
    assert result.returncode == 0, result.stdout + result.stderr
    points = json.loads(rtlctl("rally", "get", "--json", "--connect", sim.connect_url).stdout)
    assert [(p["frame"], p["alt_m"]) for p in points["points"]] == [(3, 25.0)], points
    cleared = rtlctl("rally", "clear", "--yes", "--connect", sim.connect_url)
    assert cleared.returncode == 0, cleared.stdout + cleared.stderr
