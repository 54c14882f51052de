"""Parameter files: parse errors name file and line; every format round-trips."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtlctl.base.errors import UsageError
from rtlctl.base.outpaths import write_atomically
from rtlctl.base.paramcodec import ParamType, to_float32
from rtlctl.params.formats import (
    ExportRow,
    Format,
    detect_format,
    dump,
    read_profile,
)
from rtlctl.params.validate import validate_offline, values_match

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "profiles"


def _write(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_yaml_profile(tmp_path: Path) -> None:
    path = _write(tmp_path, "p.yaml", "format: rtlctl-profile/1\nvehicle: mc\nparams:\n"
                  "  RTL_RETURN_ALT: 40\n  RTL_CONE_ANG: 45  # deg\n")
    prof = read_profile(path)
    assert prof.format == "yaml" and prof.vehicle == "mc"
    assert [(e.name, e.raw, e.line) for e in prof.entries] == [
        ("RTL_RETURN_ALT", "40", 4), ("RTL_CONE_ANG", "45", 5)]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("params:\n  RTL_RETURN_ALT: 40\n  RTL_RETURN_ALT: 50\n", "line 3"),
        ("params: [1, 2]\n", "mapping"),
        ("parms:\n  RTL_RETURN_ALT: 40\n", "unknown key 'parms'"),
        ("params:\n  RTL_RETURN_ALT: [40]\n", "single number"),
        ("params:\n  RTL_RETURN_ALT: 40\n bad: : :\n", "YAML"),
        ("- a\n- b\n", "mapping"),
        ("vehicle: boat\nparams:\n  RTL_RETURN_ALT: 4\n", "vehicle 'boat'"),
        ("description: x\n", "no 'params:'"),
        ("params:\n", "no parameters"),
    ],
)
def test_yaml_errors(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(UsageError) as exc:
        read_profile(_write(tmp_path, "bad.yaml", text))
    assert needle in exc.value.message and "\n" not in exc.value.message
    assert "bad.yaml" in exc.value.message


def test_yaml_values_reach_validation_as_written(tmp_path: Path) -> None:
    for raw in ("60m", ".nan", ".inf", "", "yes"):
        prof = read_profile(_write(tmp_path, "v.yaml", f"params:\n  RTL_RETURN_ALT: {raw}\n"))
        with pytest.raises(UsageError) as exc:
            validate_offline(prof.settings())
        assert "v.yaml line 2" in exc.value.message


def test_qgc_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "x.params", "# Onboard parameters\n#\n"
                  "1\t1\tRTL_RETURN_ALT\t40.000000000000000000\t9\n"
                  "1\t1\tRTL_CONE_ANG\t45\t6\n1\t100\tCAM_X\t1\t6\n")
    prof = read_profile(path)
    assert prof.format == "qgc"
    assert [(e.name, e.raw, e.declared_type) for e in prof.entries] == [
        ("RTL_RETURN_ALT", "40.000000000000000000", ParamType.FLOAT),
        ("RTL_CONE_ANG", "45", ParamType.INT32)]
    assert "component 100" in prof.warnings[0]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("1\t1\tRTL_RETURN_ALT\t40\n", "5 tab-separated"),
        ("1\t1\tRTL_RETURN_ALT\t40\t10\n", "type '10'"),
        ("a\t1\tRTL_RETURN_ALT\t40\t9\n", "sysid"),
        ("1\t1\tRTL_RETURN_ALT\t40\t9\n1\t1\tRTL_RETURN_ALT\t41\t9\n", "line 1"),
    ],
)
def test_qgc_errors(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(UsageError) as exc:
        read_profile(_write(tmp_path, "bad.params", text))
    assert needle in exc.value.message


def test_mavproxy_and_mission_planner(tmp_path: Path) -> None:
    prof = read_profile(_write(tmp_path, "a.parm",
                               "# saved\nRTL_RETURN_ALT     40.000000\nRTL_CONE_ANG 45 # c\n"))
    assert prof.format == "mavproxy"
    assert [(e.name, e.raw) for e in prof.entries] == [
        ("RTL_RETURN_ALT", "40.000000"), ("RTL_CONE_ANG", "45")]
    prof = read_profile(_write(tmp_path, "b.param", "#NOTE: x\nRTL_RETURN_ALT,40\n"))
    assert [(e.name, e.raw, e.line) for e in prof.entries] == [("RTL_RETURN_ALT", "40", 2)]


def test_mavproxy_errors(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="line 2"):
        read_profile(_write(tmp_path, "a.parm", "RTL_RETURN_ALT 40\nRTL_CONE_ANG 45 1\n"))


def test_missing_and_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no such file"):
        read_profile(str(tmp_path / "nope.yaml"))
    with pytest.raises(UsageError, match="directory"):
        read_profile(str(tmp_path))
    p = tmp_path / "bin.parm"
    p.write_bytes(b"\xff\xfe\x00RTL")
    with pytest.raises(UsageError, match="UTF-8"):
        read_profile(str(p))


def test_detect_format() -> None:
    assert detect_format("x.txt", "# c\n1\t1\tA\t1\t9\n") == "qgc"
    assert detect_format("x.txt", "A 1\n") == "mavproxy"
    assert detect_format("x.txt", "params:\n  A: 1\n") == "yaml"
    assert detect_format("x.YML", "A 1") == "yaml"


_value = st.one_of(
    st.builds(lambda n: ("RTL_CONE_ANG", ParamType.INT32, n), st.sampled_from([0, 25, 45, 90])),
    st.builds(lambda x: ("RTL_RETURN_ALT", ParamType.FLOAT, to_float32(x)),
              st.floats(0, 1e7, allow_nan=False)),
    st.builds(lambda x: ("RTL_LAND_DELAY", ParamType.FLOAT, to_float32(x)),
              st.floats(-1, 1e4, allow_nan=False)),
    st.builds(lambda x: ("NAV_LOITER_RAD", ParamType.FLOAT, to_float32(x)),
              st.floats(25, 1000, allow_nan=False)),
)


@settings(max_examples=60, deadline=None)
@given(rows=st.lists(_value, min_size=1, max_size=4, unique_by=lambda r: r[0]),
       fmt=st.sampled_from(["yaml", "qgc", "mavproxy"]))
def test_every_format_round_trips(tmp_path_factory: pytest.TempPathFactory,
                                  rows: list[tuple[str, ParamType, float]], fmt: Format) -> None:
    d = tmp_path_factory.mktemp("rt")
    export = [ExportRow(n, t, v, "m", "a\ndescription") for n, t, v in rows]
    ext = {"yaml": "yaml", "qgc": "params", "mavproxy": "parm"}[fmt]
    path = str(d / f"out.{ext}")
    write_atomically(path, dump(fmt, export, header="test", vehicle="mc"))
    prof = read_profile(path)
    assert prof.format == fmt
    targets = validate_offline(prof.settings())
    assert [t.name for t in targets] == [r[0] for r in rows]
    for t, (_, ptype, v) in zip(targets, rows, strict=True):
        assert t.type is ptype
        assert values_match(ptype, t.value, v)
        if ptype is ParamType.FLOAT:
            assert to_float32(float(t.value)) == v  # exact, not just within tolerance


def test_atomic_write_leaves_no_temp_and_keeps_old_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "p.yaml"
    target.write_text("old\n")
    write_atomically(str(target), "new\n")
    assert target.read_text() == "new\n"
    assert sorted(os.listdir(tmp_path)) == ["p.yaml"]
    with pytest.raises(UsageError, match="does not exist"):
        write_atomically(str(tmp_path / "no" / "p.yaml"), "x")


@pytest.mark.parametrize("name", ["default.yaml", "quad.params", "quad.parm"])
def test_examples_validate(name: str) -> None:
    prof = read_profile(str(EXAMPLES / name))
    targets = validate_offline(prof.settings())
    assert {t.name for t in targets} >= {"RTL_RETURN_ALT", "RTL_CONE_ANG"}
