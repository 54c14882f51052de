"""Checklist files: the examples load; every kind of mistake is one line naming line and field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rtlctl.base.snapshot import FlightMode
from rtlctl.checklist import Checklist, ChecklistError, load_checklist, parse_checklist
from rtlctl.checklist.model import (
    ArmedStep,
    BatteryStep,
    ConfirmStep,
    GpsFix,
    GpsStep,
    HomeStep,
    LinkStep,
    ModeStep,
    ParamsStep,
    ReturnAltitudeStep,
    ReturnAvailableStep,
    WaitStep,
)
from rtlctl.core.returnlogic import Rule

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples" / "checklists"
PROFILE = REPO / "examples" / "profiles" / "default.yaml"


def parse(text: str, tmp_path: Path) -> Checklist:
    path = tmp_path / "list.yaml"
    path.write_text(text)
    return load_checklist(path)


def error(text: str, tmp_path: Path) -> str:
    with pytest.raises(ChecklistError) as info:
        parse(text, tmp_path)
    message = info.value.message
    assert "\n" not in message
    return message


@pytest.mark.parametrize("name", ["preflight.yaml", "post-config.yaml"])
def test_examples_load(name: str) -> None:
    cl = load_checklist(EXAMPLES / name)
    assert cl.steps
    assert all(s.line > 0 for s in cl.steps)
    assert all(p.exists() for p in cl.profiles)


def test_every_step_type_and_shorthand(tmp_path: Path) -> None:
    (tmp_path / "p.yaml").write_text(PROFILE.read_text())
    text = """
name: All
stop_on_fail: true
steps:
  - gps: {min_fix: rtk, min_satellites: 10, max_hdop: 1.2}
  - gps
  - home: {max_distance_m: 3}
  - battery: {min_percent: 50, min_voltage_v: 14.8}
  - params: p.yaml
  - params: {profile: p.yaml, apply: true}
  - return_altitude: {min_m: 10, max_m: 90, rule: px4-1.13, from: [100, 0, 5]}
  - return_altitude: {max_m: 90, from: "100,0,5"}
  - return_available: {allow_fallback: false}
  - return_available:
  - link: {max_heartbeat_age_s: 1.5, max_loss_percent: 5}
  - mode: position
  - mode: [HOLD, rtl]
  - armed: false
  - confirm: "Props clear?"
  - name: settle
    wait: 2
  - wait: {until: {battery: {min_percent: 90}}, timeout_s: 5, poll_s: 0.1}
"""
    cl = parse(text, tmp_path)
    s = cl.steps
    assert cl.name == "All" and cl.stop_on_fail
    assert s[0] == GpsStep(line=5, min_fix=GpsFix.RTK, min_satellites=10, max_hdop=1.2)
    assert isinstance(s[1], GpsStep) and s[1].min_fix is GpsFix.FIX_3D  # default
    assert isinstance(s[2], HomeStep) and s[2].set and s[2].max_distance_m == 3
    assert isinstance(s[3], BatteryStep) and s[3].min_voltage_v == 14.8
    assert isinstance(s[4], ParamsStep) and s[4].profile == tmp_path / "p.yaml"
    assert isinstance(s[5], ParamsStep) and s[5].apply
    assert isinstance(s[6], ReturnAltitudeStep) and s[6].rule is Rule.PX4_1_13
    assert s[6].start_offset == (100.0, 0.0, 5.0)
    assert isinstance(s[7], ReturnAltitudeStep) and s[7].start_offset == (100.0, 0.0, 5.0)
    assert isinstance(s[8], ReturnAvailableStep) and not s[8].allow_fallback
    assert isinstance(s[9], ReturnAvailableStep) and s[9].allow_fallback
    assert isinstance(s[10], LinkStep) and s[10].max_loss_percent == 5
    assert isinstance(s[11], ModeStep) and s[11].expected == (FlightMode.POSCTL,)
    assert isinstance(s[12], ModeStep)
    assert s[12].expected == (FlightMode.HOLD, FlightMode.RETURN)
    assert isinstance(s[13], ArmedStep) and s[13].expected is False
    assert isinstance(s[14], ConfirmStep) and s[14].question == "Props clear?"
    assert isinstance(s[15], WaitStep) and s[15].seconds == 2 and s[15].title == "settle"
    assert isinstance(s[16], WaitStep) and isinstance(s[16].until, BatteryStep)
    assert s[16].timeout_s == 5 and s[16].poll_s == 0.1


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        # unknown step type, with a suggestion
        ("steps:\n  - gsp: {min_fix: 3d}\n", ["line 2", "step 1", "unknown step type 'gsp'",
                                              "did you mean 'gps'"]),
        # unknown field
        ("steps:\n  - gps:\n      min_sats: 8\n", ["line 3", "step 1 (gps)", "field 'min_sats'",
                                                   "min_satellites"]),
        # wrong types
        ("steps:\n  - gps: {min_satellites: eight}\n",
         ["line 2", "field 'min_satellites'", "whole number"]),
        ("steps:\n  - battery:\n      min_percent: 150\n",
         ["line 3", "field 'min_percent'", "≤ 100"]),
        ("steps:\n  - armed: maybe\n", ["line 2", "field 'expected'", "true or false"]),
        ("steps:\n  - gps: {min_fix: 4d}\n", ["line 2", "field 'min_fix'", "2d, 3d or rtk"]),
        ("steps:\n  - mode: CRUISE\n", ["line 2", "field 'expected'", "not a flight mode"]),
        ("steps:\n  - return_altitude: {min_m: 50, max_m: 20}\n",
         ["line 2", "field 'min_m'", "above max_m"]),
        ("steps:\n  - return_altitude: {rule: px4-2.0, max_m: 9}\n",
         ["line 2", "field 'rule'", "px4-1.16"]),
        ("steps:\n  - return_altitude: {max_m: 9, from: [1, 2]}\n",
         ["line 2", "field 'from'", "[NORTH, EAST, UP]"]),
        ("steps:\n  - battery: {}\n", ["line 2", "battery checks nothing"]),
        ("steps:\n  - confirm:\n", ["line 2", "field 'question'", "required"]),
        ("steps:\n  - wait: {until: {confirm: x}}\n", ["line 2", "cannot be waited for"]),
        ("steps:\n  - wait: {timeout_s: 3}\n", ["line 2", "seconds"]),
        ("steps:\n  - wait:\n      until: {gps: {min_sats: 3}}\n",
         ["line 3", "until gps", "field 'min_sats'"]),
        ("steps:\n  - gps: {}\n    battery: {min_percent: 3}\n",
         ["line 3", "field 'battery'", "one step per list item"]),
        ("steps:\n  - gps:\n    min_fix: 3d\n", ["line 3", "field 'min_fix'", "indent"]),
        ("steps:\n  - gps: {min_fix: 3d, min_fix: 2d}\n", ["line 2", "given twice"]),
        ("name: x\nstep:\n  - gps\n", ["line 2", "field 'step'", "did you mean 'steps'"]),
        ("name: x\n", ["no steps"]),
        ("steps: []\n", ["line 1", "field 'steps'", "non-empty"]),
        ("steps:\n  - 5\n", ["line 2", "step 1", "expected a step"]),
        ("stop_on_fail: sometimes\nsteps:\n  - gps\n",
         ["line 1", "field 'stop_on_fail'", "true or false"]),
        # YAML syntax error
        ("name: x\nsteps:\n  - gps: {min_fix: 3d\n  - home\n", ["line ", "YAML syntax error"]),
        ("steps:\n- gps:\n   min_fix: 3d\n  - home: {}\n", ["line 4", "YAML syntax error"]),
        ("steps:\n\t- gps\n", ["line 2", "YAML syntax error", "spaces, not tabs"]),
        ("steps:\n  - confirm: Props: clear?\n", ["line 2", "YAML syntax error", "quoting"]),
        # missing profile
        ("steps:\n  - params: {profile: nowhere.yaml}\n",
         ["line 2", "step 1 (params)", "field 'profile'", "no such file"]),
        ("steps:\n  - params: {apply: true}\n", ["line 2", "field 'profile'", "required"]),
    ],
)
def test_bad_checklists_name_line_and_field(
    text: str, expected: list[str], tmp_path: Path
) -> None:
    message = error(text, tmp_path)
    assert message.startswith("list.yaml")
    for part in expected:
        assert part in message, message


def test_invalid_profile_is_named(tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text("params:\n  RTL_RETURN_ALT: sixty\n")
    message = error("steps:\n  - params: bad.yaml\n", tmp_path)
    assert "line 2" in message and "field 'profile'" in message
    assert "bad.yaml line 2" in message  # the profile's own line


def test_profile_paths_are_relative_to_the_checklist(tmp_path: Path) -> None:
    sub = tmp_path / "lists"
    sub.mkdir()
    (tmp_path / "p.yaml").write_text(PROFILE.read_text())
    (sub / "c.yaml").write_text("steps:\n  - params: ../p.yaml\n")
    cl = load_checklist(sub / "c.yaml")
    assert cl.profiles == (tmp_path / "p.yaml",)  # normalised: messages show a clean path


def test_missing_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(ChecklistError, match="no such file"):
        load_checklist(tmp_path / "none.yaml")
    with pytest.raises(ChecklistError, match="empty"):
        parse_checklist("", tmp_path / "e.yaml")


@pytest.mark.parametrize(
    ("text", "part"),
    [
        ("steps:\n  - gsp: {}\n", "unknown step type 'gsp'"),
        ("steps:\n  - gps: {min_satellites: x}\n", "field 'min_satellites'"),
        ("steps:\n  - gps: {min_fix: 3d\n", "YAML syntax error"),
        ("steps:\n  - params: missing.yaml\n", "field 'profile'"),
    ],
)
def test_cli_bad_checklist_exit_2_one_line(text: str, part: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    # No vehicle anywhere: the file is rejected before connecting (exit 2, not 3).
    proc = subprocess.run(
        [sys.executable, "-m", "rtlctl", "check", str(path), "--connect",
         "udpin://127.0.0.1:9", "--timeout", "0.5"],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "bad.yaml line" in lines[0] and part in lines[0]
    assert proc.stdout == ""
