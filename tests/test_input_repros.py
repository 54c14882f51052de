"""Issue 9 §2: every reproduction of a traceback or a misleading message, one test each.

Each runs the real command in-process through `main()` (what the shell runs) and asserts exit
2, exactly one `rtlctl: ` line on stderr naming the problem, and no traceback. Nothing here
reaches a vehicle: the dead port makes any attempt to connect show up as exit 3.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import MAX_FILE_BYTES, ascii_int, check_bounds, decimal, read_text_file
from tests.cli_inproc import Run, run_inproc

DEAD = ["--connect", "udpin://127.0.0.1:9"]  # nothing there; exit 3 if anything tried to connect


def _one_line(run: Run, *needles: str) -> str:
    assert run.code == 2, run
    assert run.is_one_line_error(), run
    line = run.stderr_lines[0]
    for needle in needles:
        assert needle in line, line
    return line


# ---------------------------------------------------------------- nesting


def test_profile_nested_600_deep_is_a_syntax_error(tmp_path: Path) -> None:
    f = tmp_path / "x.yaml"
    f.write_text("params: " + "[" * 600 + "]" * 600 + "\n")
    _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "nested deeper than")


def test_checklist_nested_600_deep_is_a_syntax_error(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("steps: " + "[" * 600 + "]" * 600 + "\n")
    _one_line(run_inproc(["check", str(f), *DEAD]), "c.yaml line 1", "nested deeper than")


def test_sim_params_file_nested_deep_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "p.json"
    f.write_text("[" * 100_000 + "]" * 100_000)
    _one_line(run_inproc(["sim", "--params-file", str(f), "--gcs-port", "9"]), "--params-file")


# ---------------------------------------------------------------- ASCII digits


def test_qgc_type_written_as_superscript(tmp_path: Path) -> None:
    f = tmp_path / "x.params"
    f.write_bytes(b"1\t1\tRTL_RETURN_ALT\t30\t\xc2\xb2\n")
    _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "line 1", "use 9 (FLOAT)")


def test_qgc_sysid_written_as_superscript(tmp_path: Path) -> None:
    f = tmp_path / "x.params"
    f.write_bytes(b"\xc2\xb2\t1\tRTL_RETURN_ALT\t30\t9\n")
    _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "sysid and compid")


@pytest.mark.parametrize(
    ("url", "needle"),
    [
        ("udpin://127.0.0.1:²", "port must be a number"),
        ("serial:///dev/ttyUSB0:5²", "baud rate must be a number"),
        ("udpin://[::1]:14540", "IPv4"),
        ("serial:COM3", "serial://COM3:57600"),
        ("udpin://localhost:14540", "udpin://127.0.0.1:14540"),
    ],
)
def test_connect_urls_get_a_true_message(url: str, needle: str) -> None:
    line = _one_line(run_inproc(["status", "--connect", url]), needle)
    assert "unknown scheme" not in line and "udpin://serial" not in line


def test_value_with_superscript_digit_is_not_a_number(tmp_path: Path) -> None:
    f = tmp_path / "p.parm"
    f.write_text("RTL_RETURN_ALT 3²\n")
    _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "is not a number")


# ---------------------------------------------------------------- huge numbers


def test_checklist_number_of_400_digits(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("steps:\n  - battery: {min_percent: 1" + "0" * 400 + "}\n")
    _one_line(run_inproc(["check", str(f), *DEAD]), "min_percent", "too large", "≤ 100")


def test_checklist_return_altitude_from_of_400_digits(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("steps:\n  - return_altitude: {min_m: 1, from: [1" + "0" * 400 + ", 0, 20]}\n")
    _one_line(run_inproc(["check", str(f), *DEAD]), "'from'", "100000")


def test_profile_int_of_400_digits(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text("params:\n  RTL_RETURN_ALT: 1" + "0" * 400 + "\n")
    _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "RTL_RETURN_ALT")


def test_sim_start_1e400_is_refused_before_the_loop_starts() -> None:
    _one_line(run_inproc(["sim", "--start", "1e400,0,20", "--gcs-port", "9"]), "--start")


# ---------------------------------------------------------------- paths


def test_checklist_profile_of_an_unknown_user(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text('steps:\n  - params: "~nosuchuser/p.yaml"\n')
    _one_line(run_inproc(["check", str(f), *DEAD]), "~nosuchuser", "no such user")


def test_checklist_profile_name_of_300_characters(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("steps:\n  - params: " + "a" * 300 + ".yaml\n")
    _one_line(run_inproc(["check", str(f), *DEAD]), "too long")


def test_profile_name_of_300_characters(tmp_path: Path) -> None:
    _one_line(
        run_inproc(["set-params", str(tmp_path / ("a" * 300 + ".yaml")), "--yes", *DEAD]),
        "too long",
    )


def test_plot_of_a_file_that_is_not_a_recording(tmp_path: Path) -> None:
    f = tmp_path / "passwd"
    f.write_text("root:x:0:0:root:/root:/bin/bash\nbin:x:1:1:bin,extra,fields:/bin:/x\n")
    _one_line(run_inproc(["plot", str(f), "-o", str(tmp_path / "x.png")]), "no sample")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["set-params", "/dev/zero", "--yes", *DEAD],
        ["diff", "/dev/zero", *DEAD],
        ["check", "/dev/zero", *DEAD],
        ["plot", "/dev/zero", "-o", "/tmp/never-written-by-rtlctl-tests.png"],
        ["plan", "--from", "150,0,20", "--profile", "/dev/zero"],
        ["sim", "--params-file", "/dev/zero", "--gcs-port", "9"],
    ],
)
def test_devices_are_refused_before_reading(args: list[str]) -> None:
    _one_line(run_inproc(args), "not a regular file")


def test_files_over_1_mib_are_refused(tmp_path: Path) -> None:
    f = tmp_path / "big.parm"
    f.write_text("# padding\n" * (MAX_FILE_BYTES // 10 + 1))
    _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "larger than 1 MiB")


# ---------------------------------------------------------------- bounds said in the message


def test_checklist_wait_of_1e308_seconds(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("steps:\n  - wait: {seconds: 1.0e+308}\n")
    _one_line(run_inproc(["check", str(f), *DEAD]), "seconds", "≤ 3600")


def test_checklist_wait_1e3_is_a_number(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("steps:\n  - wait: 1e3\n  - wait: {seconds: 1e9}\n")
    line = _one_line(run_inproc(["check", str(f), *DEAD]), "line 3", "≤ 3600")
    assert "expected a number" not in line


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "1e300"])
def test_sim_latency_outside_its_range(value: str) -> None:
    _one_line(run_inproc(["sim", "--latency", value, "--gcs-port", "9"]), "--latency", "10000")


@pytest.mark.parametrize("command", ["status", "get-params", "check", "return", "watch"])
@pytest.mark.parametrize("value", ["nan", "1e300", "inf", "0"])
def test_timeout_outside_its_range(command: str, value: str, tmp_path: Path) -> None:
    args = [command]
    if command == "check":
        f = tmp_path / "c.yaml"
        f.write_text("steps:\n  - armed: false\n")
        args.append(str(f))
    line = _one_line(run_inproc([*args, "--timeout", value, *DEAD]), "--timeout", "3600")
    assert "e+300" not in line or "out of range" in line


def test_nan_in_a_profile_is_not_told_to_drop_a_unit(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text("params:\n  RTL_RETURN_ALT: .nan\n")
    line = _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "not a finite number")
    assert "unit" not in line


def test_a_number_with_a_unit_is_told_to_drop_it(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text("params:\n  RTL_RETURN_ALT: 60m\n")
    _one_line(run_inproc(["set-params", str(f), "--yes", *DEAD]), "leave out the unit")


# ---------------------------------------------------------------- the input module


def test_ascii_int_refuses_what_isdigit_lets_through() -> None:
    assert "²".isdigit() and "٣".isdigit()
    assert ascii_int("²") is None and ascii_int("٣") is None and ascii_int("3") == 3
    assert ascii_int("1" * 19) is None  # past any port, baud, sysid or type


def test_decimal_is_ascii_and_keeps_huge_values_as_inf() -> None:
    assert decimal("1e3") == 1000.0 and decimal(" -2.5 ") == -2.5
    assert decimal("1e400") == float("inf")
    assert decimal("٣") is None and decimal("nan") is None and decimal("0x10") is None


def test_check_bounds_says_the_bounds() -> None:
    with pytest.raises(UsageError, match=r"\[0.1, 3600\] s"):
        check_bounds(float("nan"), "--timeout", 0.1, 3600, unit="s")


def test_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    import os

    fifo = tmp_path / "p.yaml"
    os.mkfifo(fifo)
    with pytest.raises(UsageError, match="not a regular file"):
        read_text_file(fifo, "profile", "give a file")
