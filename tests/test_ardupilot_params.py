"""set-params / get-params / diff on an ArduCopter, end to end through MAVSDK over UDP, against a
pymavlink ArduCopter that behaves as 4.6.3 was measured to (tests/fake_arducopter.py): C-cast
integers, no range checks, saturating INT16 — and, on demand, lying echoes."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

from tests.fake_arducopter import FakeArduCopter, fake_arducopter
from tests.fake_px4 import free_udp_port

ROOT = Path(__file__).resolve().parents[1]
PROFILE = str(ROOT / "examples/profiles/default.yaml")


def rtlctl(fake: FakeArduCopter, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtlctl", *args, "--connect", f"udpin://127.0.0.1:{fake.gcs_port}",
         "--timeout", "10"], cwd=ROOT, capture_output=True, text=True, timeout=90)


def bytewise(value: int) -> float:
    return float(struct.unpack("<f", struct.pack("<i", value))[0])


def doc(result: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    parsed: dict[str, Any] = json.loads(result.stdout)
    return parsed


def test_the_examples_profile_lands_in_ardupilot_units_c_cast() -> None:
    with fake_arducopter(free_udp_port()) as fake:
        result = rtlctl(fake, "set-params", PROFILE, "--yes", "--json")
        assert result.returncode == 0, result.stderr
        report = doc(result)
        assert report["vehicle"]["autopilot"] == "ArduPilot" and report["result"] == "applied"
        # the vehicle's own store, not rtlctl's word: 40 m → 4000 cm, 2 s → 2000 ms
        assert fake.value("RTL_ALT") == 4000 and fake.value("RTL_LOIT_TIME") == 2000
        assert fake.raw_sets, "nothing was sent"
        for name, raw, _ in fake.raw_sets:  # every integer C-cast, never a PX4 bit pattern
            assert raw == float(int(raw)) and raw != bytewise(int(fake.value(name)))
        assert {n for n, _, _ in fake.raw_sets} == {"RTL_ALT", "RTL_LOIT_TIME"}


def test_values_the_vehicle_would_mangle_are_refused_before_sending() -> None:
    with fake_arducopter(free_udp_port()) as fake:
        cases = {
            ("--set", "RTL_LOIT_TIME=3e9"): "INT32",  # crashed the real SITL, twice
            ("--land-delay", "3000000"): "INT32",  # the same 3e9 ms, from seconds
            ("--climb-min", "400"): "INT16",  # 40000 cm: ArduPilot would store 32767
            ("--set", "RTL_ALT=-5"): "out of range for ArduCopter 4.6",
            ("--return-alt", "40.123"): "not a whole number",
            ("--set", "RTL_RETURN_ALT=40"): "return_alt_m",  # PX4's name: never "skipped"
            ("--descend-alt", "15"): "final_alt_m",
        }
        for args, words in cases.items():
            result = rtlctl(fake, "set-params", *args, "--yes")
            assert result.returncode == 2, (args, result.stderr)
            assert words in result.stderr and result.stderr.count("\n") == 1, result.stderr
        assert fake.param_sets == []


def test_success_echo_while_storing_another_value_is_a_failure_and_rolls_back() -> None:
    with fake_arducopter(free_udp_port()) as fake:
        fake.store_instead["RTL_ALT"] = 1500  # echoes 4000 ("SUCCESS"), keeps 1500
        result = rtlctl(fake, "set-params", PROFILE, "--yes", "--json")
        assert result.returncode == 4, result.stderr
        report = doc(result)
        assert report["result"] == "rolled-back"
        rows = {p["name"]: p for p in report["params"]}
        assert rows["RTL_ALT"]["outcome"] == "refused" and rows["RTL_ALT"]["final"] == 1500
        assert rows["RTL_LOIT_TIME"]["outcome"] == "rolled-back"
        assert fake.value("RTL_LOIT_TIME") == 5000 and fake.value("RTL_ALT") == 1500


def test_wrong_type_echo_while_the_value_changed_reports_the_truth() -> None:
    with fake_arducopter(free_udp_port()) as fake:
        fake.wrong_type_echo.add("RTL_ALT")  # what makes MAVSDK say WRONG_TYPE
        result = rtlctl(fake, "set-params", "--return-alt", "40", "--yes", "--json")
        assert result.returncode == 0, result.stderr
        rows = {p["name"]: p for p in doc(result)["params"]}
        assert rows["RTL_ALT"]["outcome"] == "written" and rows["RTL_ALT"]["final"] == 4000
        assert fake.value("RTL_ALT") == 4000


def test_get_params_in_mission_planner_format_round_trips(tmp_path: Path) -> None:
    with fake_arducopter(free_udp_port()) as fake:
        out = tmp_path / "copter.param"
        result = rtlctl(fake, "get-params", "-o", str(out), "--json")
        assert result.returncode == 0, result.stderr
        types = {p["name"]: p["type"] for p in doc(result)["params"]}
        assert types["RTL_ALT"] == "INT32" and types["RTL_ALT_FINAL"] == "INT16"
        assert types["RTL_ALT_TYPE"] == "INT8" and types["RTL_CONE_SLOPE"] == "FLOAT"
        text = out.read_text()
        assert "RTL_ALT,1500\n" in text and "ArduCopter 4.6.3" in text
        again = rtlctl(fake, "set-params", str(out), "--yes", "--json")
        assert again.returncode == 0 and doc(again)["result"] == "no-change", again.stderr
        differs = rtlctl(fake, "diff", PROFILE, "--json")
        assert differs.returncode == 1
        status = {p["name"]: p["status"] for p in doc(differs)["params"]}
        assert status == {"RTL_ALT": "differs", "RTL_LOIT_TIME": "differs",
                          "RTL_ALT_FINAL": "same", "RTL_CLIMB_MIN": "same",
                          "RTL_CONE_SLOPE": "same"}
        assert fake.param_sets == []
