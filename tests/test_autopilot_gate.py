"""The safety gate: an autopilot (or a command on it) rtlctl does not fully support is refused
with exit 9 naming it, before anything is sent — never reported as configured (issue 12)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rtlctl.base.errors import ExitCode, UnsupportedAutopilotError
from rtlctl.core.autopilots import ARDUPILOT, PX4, Command, describe, require
from tests.fake_px4 import fake_px4, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
ARDUCOPTER_4_6_3 = 0x040603FF
MAV_TYPE_FIXED_WING = 1


class Info:
    def __init__(self, autopilot: str, vehicle_type: str, release: str | None) -> None:
        self.autopilot, self.vehicle_type, self.release = autopilot, vehicle_type, release


def test_px4_supports_every_command() -> None:
    for command in Command:
        assert require(Info("PX4", "mc", "1.16.0"), command) is PX4


def test_names_the_firmware_and_release() -> None:
    assert describe(Info("ArduPilot", "mc", "4.6.3")) == "ArduCopter 4.6.3"
    assert describe(Info("ArduPilot", "fw", None)) == "ArduPlane (release unknown)"
    assert describe(Info("PX4", "vtol", "1.15.2")) == "PX4 1.15.2"
    assert ARDUPILOT.supports("fw", Command.STATUS)


@pytest.mark.parametrize("info", [Info("other", "mc", None), Info("ArduPilot", "fw", "4.5.7")])
def test_unsupported_autopilots_are_refused_for_everything_but_status(info: Info) -> None:
    for command in Command:
        if command is Command.STATUS:
            continue
        with pytest.raises(UnsupportedAutopilotError) as exc:
            require(info, command)
        assert exc.value.exit_code == ExitCode.UNSUPPORTED and int(exc.value.exit_code) == 9
        assert describe(info) in exc.value.message and "nothing was sent" in exc.value.message


def _rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=90)


def test_arduplane_set_params_is_refused_on_the_wire_exit_9() -> None:
    """The field report: an ArduPilot told "nothing was written", exit 0. Now: exit 9, one line
    naming the autopilot, and not one PARAM_SET sent."""
    port = free_udp_port()
    params = {"RTL_ALT": (1500.0, "INT32")}
    with fake_px4(port, autopilot=3, mav_type=MAV_TYPE_FIXED_WING,
                  flight_sw_version=ARDUCOPTER_4_6_3, params=params) as fake:
        result = _rtlctl("set-params", "--return-alt", "40", "--yes", "--connect",
                         f"udpin://127.0.0.1:{port}", "--timeout", "10")
        assert result.returncode == 9, result.stderr
        assert result.stderr.count("\n") == 1 and "ArduPlane 4.6.3" in result.stderr
        assert "Traceback" not in result.stderr
        assert fake.param_sets == []


def test_generic_autopilot_return_is_refused_exit_9() -> None:
    port = free_udp_port()
    with fake_px4(port, autopilot=0) as fake:
        result = _rtlctl("return", "--yes", "--connect", f"udpin://127.0.0.1:{port}",
                         "--timeout", "10")
        assert result.returncode == 9, result.stderr
        assert "not an autopilot rtlctl supports" in result.stderr
        # only MAVSDK's own requests (message interval, REQUEST_MESSAGE, capabilities)
        sent = {c for c, _ in fake.commands} - {511, 512, 520}
        assert sent == set()
