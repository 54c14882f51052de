"""Pure parts of ArduCopter support: neutral keys → ArduPilot's names and units (exact or
refused), validation per family (widths, ranges, C-cast exactness), the plan's rule choice."""

from __future__ import annotations

from decimal import Decimal

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtlctl.base.errors import UsageError
from rtlctl.base.waypoints import RallyPoint
from rtlctl.core.autopilots import ARDUPILOT, PX4, Command, describe, require
from rtlctl.core.autopilots.neutral import native_settings
from rtlctl.core.planning import Places, Start, VehicleFacts, build_report
from rtlctl.core.returnlogic import Airframe, Rule, version_for_release
from rtlctl.core.settings import Setting
from rtlctl.params.validate import validate_offline


def ap(settings: list[Setting], release: tuple[int, int] | None = (4, 6)) -> list[Setting]:
    return native_settings(settings, ARDUPILOT, "ArduCopter 4.6.3", release)


def test_neutral_keys_land_in_each_autopilots_names_and_units() -> None:
    given_ = [Setting("return_alt_m", "40", "p line 1"), Setting("land_delay_s", "2.5", "p"),
              Setting("climb_min_m", "1.5", "p"), Setting("speed_m_s", "8", "p"),
              Setting("final_alt_m", "0", "p"), Setting("cone_slope", "3", "p")]
    out = {s.name: s.raw for s in ap(given_)}
    assert out == {"RTL_ALT": "4000", "RTL_LOIT_TIME": "2500", "RTL_CLIMB_MIN": "150",
                   "RTL_SPEED": "800", "RTL_ALT_FINAL": "0", "RTL_CONE_SLOPE": "3"}
    metres = {s.name: s.raw for s in ap(given_[:1], (4, 7))}
    assert metres == {"RTL_ALT_M": "40"}  # 4.7's metre names when the release has them
    px4 = native_settings(given_[:2], PX4, "PX4 1.16.0", (1, 16))
    assert [(s.name, s.raw) for s in px4] == [("RTL_RETURN_ALT", "40"), ("RTL_LAND_DELAY", "2.5")]


@given(st.decimals(min_value=0, max_value=3000, places=2, allow_nan=False))
def test_centimetres_are_exact_or_refused(metres: Decimal) -> None:
    out = ap([Setting("return_alt_m", str(metres), "--return-alt")])
    assert Decimal(str(out[0].raw)) == metres * 100  # never rounded


@given(st.decimals(min_value=0, max_value=100, places=5, allow_nan=False))
def test_a_fraction_of_a_centimetre_is_a_usage_error(metres: Decimal) -> None:
    if (metres * 100) == (metres * 100).to_integral_value():
        return
    with pytest.raises(UsageError, match="not a whole number"):
        ap([Setting("return_alt_m", str(metres), "--return-alt")])


@pytest.mark.parametrize(("setting", "words"), [
    (Setting("RTL_LOIT_TIME", "3e9", "--set"), "does not fit in INT32"),
    (Setting("RTL_CLIMB_MIN", "40000", "--set"), "INT16"),
    (Setting("RTL_ALT_TYPE", "300", "--set"), "INT8"),
    (Setting("RTL_ALT", "-5", "--set"), "out of range for ArduCopter 4.6"),
    (Setting("RTL_CONE_SLOPE", "-3", "--set"), "out of range"),
    (Setting("RTL_ALT", "40.5", "--set"), "not an integer"),
])
def test_values_arducopter_would_store_wrongly_are_refused(setting: Setting, words: str) -> None:
    with pytest.raises(UsageError, match=words):
        validate_offline([setting], (4, 6), ARDUPILOT.catalogue, c_cast=True)


def test_px4_names_on_an_arducopter_say_what_to_write() -> None:
    with pytest.raises(UsageError, match="return_alt_m"):
        ap([Setting("RTL_RETURN_ALT", "40", "--set")])
    with pytest.raises(UsageError, match="final_alt_m"):
        ap([Setting("descend_alt_m", "15", "--descend-alt")])
    with pytest.raises(UsageError, match="no equivalent on PX4"):
        native_settings([Setting("climb_min_m", "1", "x")], PX4, "PX4", None)


class Info:
    autopilot, vehicle_type, release = "ArduPilot", "mc", "4.6.3"


def test_the_arducopter_gate() -> None:
    assert describe(Info()) == "ArduCopter 4.6.3"
    for command in Command:
        assert require(Info(), command) is ARDUPILOT


AP_FACTS = VehicleFacts(autopilot="ArduPilot", flight_sw_version=version_for_release(4, 6, 3))


def test_plan_names_the_rule_and_the_branch() -> None:
    report = build_report(start=Start(4.0, 8.0, 4.0, 0.0), facts=AP_FACTS, airframe=Airframe.MC,
                          in_fixed_wing=False, vehicle_params={"RTL_CLIMB_MIN": 100},
                          profile_params=None, rule_override=None)
    assert report.plan.rule is Rule.ARDUCOPTER_4_6 and report.plan.rule.label == "ArduCopter 4.6"
    assert report.rule_choice.source == "the vehicle runs ArduCopter 4.6.3"
    assert report.plan.return_alt_m == pytest.approx(12.0)
    assert report.plan.return_altitude.case.name == "AP_CONE"
    assert report.fallback_same
    with pytest.raises(UsageError, match="flies its own rule"):
        build_report(start=Start(4.0, 8.0), facts=AP_FACTS, airframe=Airframe.MC,
                     in_fixed_wing=False, vehicle_params={}, profile_params=None,
                     rule_override=Rule.PX4_1_16)


def test_ap_rally_picks_the_nearer_rally_point_as_the_destination() -> None:
    from rtlctl.core.destination import GeoPoint

    home = GeoPoint(47.0, 8.0, 500.0)
    vehicle = GeoPoint(47.002, 8.0, 520.0)  # ~222 m north
    rally = (RallyPoint(47.0019, 8.0, 30.0),)  # ~211 m north, 30 m above home
    report = build_report(start=Start(222.0, 20.0, 222.0, 0.0), facts=AP_FACTS,
                          airframe=Airframe.MC, in_fixed_wing=False, vehicle_params={},
                          profile_params=None, rule_override=None,
                          places=Places(home, vehicle, rally))
    dest = report.plan.destination
    assert dest is not None and dest.label == "rally point 1" and dest.up_m == 0.0
    assert dest.distance_m == pytest.approx(11.1, abs=0.5)
    assert report.plan.return_alt_m == pytest.approx(30.0)  # the rally point's altitude
    far = (RallyPoint(47.01, 8.0, 30.0),)  # beyond RALLY_LIMIT_KM 0.3 from the vehicle
    report = build_report(start=Start(222.0, 20.0, 222.0, 0.0), facts=AP_FACTS,
                          airframe=Airframe.MC, in_fixed_wing=False, vehicle_params={},
                          profile_params=None, rule_override=None,
                          places=Places(home, vehicle, far))
    assert report.plan.destination is None  # home
