"""--connect URL checks and the pure decoders: every user mistake gets exit 2 and a fix."""

from __future__ import annotations

import pytest

from rtlctl.base.errors import ExitCode, UsageError
from rtlctl.base.snapshot import FlightMode
from rtlctl.vehicle.decode import (
    flight_sw_version_from_parts,
    px4_flight_mode,
    release_string,
    vehicle_type_from_mav_type,
)
from rtlctl.vehicle.urls import ACCEPTED_FORMS, validate_connection_url


@pytest.mark.parametrize(
    "url",
    [
        "udpin://127.0.0.1:14540",
        "udpin://0.0.0.0:14550",
        "udpout://192.168.1.10:14550",
        "tcpout://127.0.0.1:5760",
        "tcpin://0.0.0.0:5760",
        "serial:///dev/ttyUSB0:57600",
        "serial:///dev/ttyACM0",
    ],
)
def test_accepted_urls_pass_unchanged(url: str) -> None:
    assert validate_connection_url(url) == url


@pytest.mark.parametrize(
    ("url", "fix"),
    [
        ("udpin://:14540", "udpin://127.0.0.1:14540"),
        ("udp://:14540", "udpin://0.0.0.0:14540"),
        ("tcp://127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("14540", "udpin://127.0.0.1:14540"),
        ("udpin://127.0.0.1", "udpin://127.0.0.1:14540"),
        ("udpin://127.0.0.1:99999", "udpin://127.0.0.1:14540"),
        ("serial://dev/ttyUSB0", "serial:///dev/ttyUSB0:57600"),
        ("serial:///dev/ttyUSB0:fast", "serial:///dev/ttyUSB0:57600"),
        ("", "udpin://127.0.0.1:14540"),
        ("serial:///127.0.0.1 0", "remove it"),  # found by the fuzz test: MAVSDK refuses it late
        ("udpout://my host:14550", "remove it"),
    ],
)
def test_malformed_urls_name_a_fix_and_the_accepted_forms(url: str, fix: str) -> None:
    with pytest.raises(UsageError) as err:
        validate_connection_url(url)
    assert err.value.exit_code == ExitCode.USAGE
    assert fix in err.value.message
    assert ACCEPTED_FORMS in err.value.message
    assert "\n" not in err.value.message


def test_unknown_scheme() -> None:
    with pytest.raises(UsageError, match="unknown scheme 'http'"):
        validate_connection_url("http://127.0.0.1:14540")


@pytest.mark.parametrize(
    ("custom_mode", "mode"),
    [
        (0x00010000, FlightMode.MANUAL),
        (0x00020000, FlightMode.ALTCTL),
        (0x00030000, FlightMode.POSCTL),
        (0x02040000, FlightMode.TAKEOFF),
        (0x03040000, FlightMode.HOLD),
        (0x04040000, FlightMode.MISSION),
        (0x05040000, FlightMode.RETURN),
        (0x06040000, FlightMode.LAND),
        (0x00060000, FlightMode.OFFBOARD),
        (0x00000000, FlightMode.UNKNOWN),
        (0x00070000, FlightMode.OTHER),
        (0x09040000, FlightMode.OTHER),
    ],
)
def test_px4_custom_mode_decoding(custom_mode: int, mode: FlightMode) -> None:
    assert px4_flight_mode(custom_mode) is mode


@pytest.mark.parametrize(
    ("mav_type", "kind"),
    [(2, "mc"), (13, "mc"), (14, "mc"), (1, "fw"), (22, "vtol"), (20, "vtol"), (10, "other")],
)
def test_vehicle_type(mav_type: int, kind: str) -> None:
    assert vehicle_type_from_mav_type(mav_type) == kind


def test_version_round_trip() -> None:
    assert flight_sw_version_from_parts(1, 16, 0, 5) == 0x011000FF
    assert release_string(0x011000FF) == "1.16.0"
    assert release_string(0x010F02C0) == "1.15.2-rc"
    assert release_string(0x010B0300) == "1.11.3-dev"
