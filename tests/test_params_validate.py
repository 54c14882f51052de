"""Validation: every bad input is one line naming field, value and what is allowed."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rtlctl.base.errors import UsageError
from rtlctl.base.paramcodec import ParamType, float32_text, to_float32
from rtlctl.core.autopilots import ARDUPILOT, PX4
from rtlctl.core.autopilots.px4 import consistency_warnings
from rtlctl.core.catalogue import SEED_SEVEN, boot_value, spec_for
from rtlctl.core.settings import Setting
from rtlctl.params.validate import (
    resolve_against_vehicle,
    validate_offline,
    values_match,
)


def _err(*settings: Setting, release: tuple[int, int] | None = None) -> str:
    with pytest.raises(UsageError) as exc:
        validate_offline(list(settings), release)
    msg = exc.value.message
    assert "\n" not in msg
    return msg


def test_good_profile_validates_with_types() -> None:
    ts = validate_offline([
        Setting("RTL_RETURN_ALT", "40", "--return-alt"),
        Setting("RTL_CONE_ANG", 45, "x.yaml line 3"),
        Setting("COM_RC_OVERRIDE", "1.0", "p.parm line 2"),
    ])
    assert [(t.name, t.type, t.value) for t in ts] == [
        ("RTL_RETURN_ALT", ParamType.FLOAT, 40.0),
        ("RTL_CONE_ANG", ParamType.INT32, 45),
        ("COM_RC_OVERRIDE", ParamType.INT32, 1),
    ]
    assert isinstance(ts[1].value, int)


def test_unknown_name_suggests_closest() -> None:
    msg = _err(Setting("RTL_RETURN_ALTT", "40", "--set"))
    assert "RTL_RETURN_ALTT" in msg and "did you mean RTL_RETURN_ALT" in msg
    msg = _err(Setting("rtl_cone_ang", "45", "--set"))
    assert "RTL_CONE_ANG" in msg


@pytest.mark.parametrize("value", ["30", "200", "-45", "44"])
def test_cone_angle_must_be_one_of_the_six(value: str) -> None:
    msg = _err(Setting("RTL_CONE_ANG", value, "--cone-angle"))
    assert "--cone-angle" in msg and value in msg and "0, 25, 45, 65, 80, 90" in msg


def test_cone_angle_must_be_integer() -> None:
    msg = _err(Setting("RTL_CONE_ANG", "12.7", "--cone-angle"))
    assert "not an integer" in msg and "INT32" in msg


@pytest.mark.parametrize(
    "raw", ["nan", "NaN", "inf", "-inf", "", "   ", "60m", "60 m", "forty", "1,5", None, True,
            float("nan"), float("inf"), "0x10", "4e"]
)
def test_not_a_number(raw: object) -> None:
    msg = _err(Setting("RTL_RETURN_ALT", raw, "profile.yaml line 4"))
    assert "profile.yaml line 4" in msg and "RTL_RETURN_ALT" in msg


def test_units_hint() -> None:
    assert "leave out the unit" in _err(Setting("RTL_RETURN_ALT", "60m", "--set"))


@pytest.mark.parametrize(
    ("name", "raw", "allowed"),
    [
        ("RTL_RETURN_ALT", "-5", "≥ 0 m"),
        ("RTL_MIN_DIST", "0.1", "≥ 0.5 m"),
        ("RTL_LAND_DELAY", "-3", "≥ -1 s"),
        ("NAV_LOITER_RAD", "10", "25–1000"),
        ("NAV_LOITER_RAD", "2000", "25–1000"),
        ("COM_RC_OVERRIDE", "4", "bitmask"),
        ("NAV_ACC_RAD", "0", "0.05 to 200"),
    ],
)
def test_out_of_range(name: str, raw: str, allowed: str) -> None:
    msg = _err(Setting(name, raw, "--set"))
    assert name in msg and raw in msg and allowed in msg


def test_older_release_has_older_ranges() -> None:
    validate_offline([Setting("RTL_RETURN_ALT", "200", "--return-alt")])
    msg = _err(Setting("RTL_RETURN_ALT", "200", "--return-alt"), release=(1, 13))
    assert "1.13" in msg and "0 to 150" in msg


def test_negative_loiter_radius_only_where_sign_is_direction() -> None:
    assert validate_offline([Setting("NAV_LOITER_RAD", "-80", "--set")])[0].value == -80.0
    _err(Setting("NAV_LOITER_RAD", "-80", "--set"), release=(1, 15))


def test_duplicate_name() -> None:
    msg = _err(Setting("RTL_RETURN_ALT", "40", "p.yaml line 2"),
               Setting("RTL_RETURN_ALT", "50", "--set"))
    assert "p.yaml line 2" in msg and "once" in msg


def test_declared_type_mismatch() -> None:
    msg = _err(Setting("RTL_CONE_ANG", "45", "x.params line 9", ParamType.FLOAT))
    assert "INT32" in msg and "6" in msg


def test_bad_name_syntax() -> None:
    assert "not a parameter name" in _err(Setting("RTL RETURN", "4", "--set"))
    assert "not a parameter name" in _err(Setting("A" * 17, "4", "--set"))


def test_uncatalogued_names_are_resolved_against_the_vehicle() -> None:
    s = Setting("MPC_TILTMAX_AIR", "35", "--set")
    ts = validate_offline([s])
    assert ts[0].spec is None and ts[0].type is None
    present, missing = resolve_against_vehicle(
        ts, {s.name: s}, {"MPC_TILTMAX_AIR": ParamType.FLOAT}, (1, 16))
    assert present[0].type is ParamType.FLOAT and missing == []
    with pytest.raises(UsageError, match=r"unknown parameter MPC_TILTMAX_AIR.*MPC_TILTMAX_AI"):
        resolve_against_vehicle(ts, {s.name: s}, {"MPC_TILTMAX_AI": ParamType.FLOAT}, (1, 16))


def test_catalogued_but_absent_is_missing_not_an_error() -> None:
    s = Setting("RTL_LOITER_RAD", "80", "--set")
    ts = validate_offline([s])
    present, missing = resolve_against_vehicle(ts, {s.name: s}, {}, (1, 11))
    assert present == [] and missing == ["RTL_LOITER_RAD"]


def test_consistency_warnings() -> None:
    w = consistency_warnings({"RTL_RETURN_ALT": 20.0, "RTL_DESCEND_ALT": 30.0}, "mc", (1, 16))
    assert len(w) == 1 and "above RTL_RETURN_ALT" in w[0]
    w = consistency_warnings({"RTL_LAND_DELAY": -1.0}, "mc")
    assert "never lands" in w[0]
    assert consistency_warnings({"RTL_LAND_DELAY": -1.0}, "fw") == []


def test_each_family_warns_in_its_own_parameters() -> None:
    """set-params asks the vehicle's family for its warnings (no "is PX4?" in params/)."""
    assert PX4.profile_warnings({"RTL_LAND_DELAY": -1.0}, "mc", None) == consistency_warnings(
        {"RTL_LAND_DELAY": -1.0}, "mc")
    assert "RTL_LAND_DELAY" in PX4.warning_param_names
    w = ARDUPILOT.profile_warnings({"RTL_ALT_FINAL": 200.0, "RTL_CONE_SLOPE": 0.3}, "mc", None)
    assert any("RTL_ALT_FINAL 200" in x and "hovering 2 m" in x for x in w), w
    assert any("RTL_CONE_SLOPE 0.3 is below 0.5" in x for x in w), w
    assert ARDUPILOT.profile_warnings({"RTL_LAND_DELAY": -1.0}, "mc", None) == []


def test_catalogue_matches_reference() -> None:
    for name in SEED_SEVEN:
        assert spec_for(name) is not None
    cone = spec_for("RTL_CONE_ANG")
    assert cone is not None and cone.type is ParamType.INT32
    assert sorted(cone.values) == [0, 25, 45, 65, 80, 90]
    assert spec_for("RTL_LOITER_RAD", (1, 11)) is None
    assert spec_for("RTL_LOITER_RAD", (1, 12)) is not None
    min_dist = spec_for("RTL_MIN_DIST", (1, 11))
    assert min_dist is not None and min_dist.default == 5.0
    assert boot_value("RTL_RETURN_ALT", "mc") == 30.0
    assert boot_value("RTL_LAND_DELAY", "fw") == -1.0
    assert boot_value("RTL_CONE_ANG", "vtol") == 45.0


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_float32_text_round_trips(x: float) -> None:
    assert to_float32(float(float32_text(x))) == to_float32(x)


@given(st.floats(min_value=0, max_value=1e6, allow_nan=False))
def test_return_alt_any_nonnegative_number_validates(x: float) -> None:
    t = validate_offline([Setting("RTL_RETURN_ALT", repr(x), "--return-alt")])[0]
    assert values_match(ParamType.FLOAT, t.value, x)


@given(st.text(max_size=8))
def test_arbitrary_text_never_crashes(raw: str) -> None:
    try:
        t = validate_offline([Setting("RTL_RETURN_ALT", raw, "--set")])[0]
    except UsageError as exc:
        assert "\n" not in exc.message
    else:
        assert math.isfinite(float(t.value)) and float(t.value) >= 0


def test_values_match_tolerances() -> None:
    assert values_match(ParamType.FLOAT, 40.0, 40.0000001)
    assert not values_match(ParamType.FLOAT, 40.0, 40.01)
    assert values_match(ParamType.INT32, 45, 45.0)
    assert not values_match(ParamType.INT32, 45, 46)
    assert not values_match(ParamType.FLOAT, float("nan"), float("nan"))
