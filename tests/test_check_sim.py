"""`rtlctl check` against `rtlctl sim`: every step type passes, then fails on purpose."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SimFactory
from tests.ports import READ_COMMANDS

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples"
pytestmark = pytest.mark.flight

# The sim's multicopter boot values (px4-reference.md §8), as a profile the vehicle matches.
BOOT_PROFILE = """params:
  RTL_RETURN_ALT: 30
  RTL_DESCEND_ALT: 10
  RTL_LAND_DELAY: 0
  RTL_CONE_ANG: 45
  NAV_ACC_RAD: 2
"""

PASSING = """name: Everything passes
steps:
  - wait: {until: {gps: {min_fix: 3d, min_satellites: 8}}, timeout_s: 20}
  - gps: {min_fix: 3d, min_satellites: 8, max_hdop: 2}
  - home: {set: true, max_distance_m: 5}
  - battery: {min_percent: 50, min_voltage_v: 12}
  - link: {max_heartbeat_age_s: 3, max_loss_percent: 50}
  - params: boot.yaml
  - return_altitude: {min_m: 29, max_m: 31, from: [150, 0, 20]}
  - return_available
  - return_available: {allow_fallback: false}
  - mode: [HOLD, POSCTL]
  - armed: false
  - confirm: "Props clear?"
  - wait: 0.2
"""


def rtlctl(*args: str, timeout: float = 90, cwd: Path | None = None,
           env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, env=env, stdin=subprocess.DEVNULL)


def check_json(path: Path, url: str, *extra: str) -> tuple[int, dict[str, Any]]:
    proc = rtlctl("check", str(path), "--json", "--connect", url, "--timeout", "10", *extra)
    assert proc.returncode in (0, 1), proc.stderr
    return proc.returncode, json.loads(proc.stdout)


def by_type(doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {f"{s['index']}:{s['type']}": s for s in doc["steps"]}


def write(tmp_path: Path, name: str, text: str) -> Path:
    (tmp_path / "boot.yaml").write_text(BOOT_PROFILE)
    path = tmp_path / name
    path.write_text(text)
    return path


def test_every_step_passes_then_fails(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim = sim_factory(vehicle="mc")
    path = write(tmp_path, "pass.yaml", PASSING)
    junit = tmp_path / "report.xml"
    code, doc = check_json(path, sim.connect_url, "--yes", "--junit", str(junit))
    assert code == 0, [s["message"] for s in doc["steps"] if s["status"] != "pass"]
    assert doc["status"] == "pass" and doc["vehicle"]["release"] == "1.16.0"
    types = {s["type"] for s in doc["steps"]}
    assert types == {"wait", "gps", "home", "battery", "link", "params", "return_altitude",
                     "return_available", "mode", "armed", "confirm"}
    ra = next(s for s in doc["steps"] if s["type"] == "return_altitude")
    assert ra["measured"]["return_altitude_m"] == pytest.approx(30.0)  # RTL_RETURN_ALT, beyond MIN
    suite = ET.parse(junit).getroot()
    assert suite.get("tests") == str(len(doc["steps"])) and suite.get("failures") == "0"

    # Now break the vehicle on purpose: poor GPS, low battery, no home, parameters off.
    assert sim.send("gps 2 4 5.0").startswith("ok")
    assert sim.send("battery 20").startswith("ok")
    assert sim.send("clear-home").startswith("ok")
    assert sim.send("param RTL_RETURN_ALT 55").startswith(("ok", "param"))
    failing = write(tmp_path, "fail.yaml", """name: Everything fails
steps:
  - gps: {min_fix: 3d, min_satellites: 8, max_hdop: 2}
  - home: {set: true}
  - battery: {min_percent: 50}
  - params: boot.yaml
  - return_altitude: {min_m: 60, from: [150, 0, 20]}
  - return_available
  - link: {max_heartbeat_age_s: 0.000001}
  - mode: POSCTL
  - armed: true
  - confirm: "Props clear?"
  - wait: {until: {battery: {min_percent: 90}}, timeout_s: 1, poll_s: 0.2}
""")
    junit2 = tmp_path / "fail.xml"
    mark = sim.mark()
    code, doc = check_json(failing, sim.connect_url, "--junit", str(junit2))  # no --yes, no tty
    assert code == 1
    steps = doc["steps"]
    assert [s["status"] for s in steps] == ["fail"] * len(steps), [
        (s["type"], s["status"], s["message"]) for s in steps]
    msg = {s["type"]: s["message"] for s in steps}
    assert "2D fix" in msg["gps"] and "4 satellites" in msg["gps"] and "HDOP 5.00" in msg["gps"]
    assert "no home position" in msg["home"]
    assert "battery 20 %" in msg["battery"]
    assert "RTL_RETURN_ALT 55 (profile 30)" in msg["params"]
    ra = next(s for s in steps if s["type"] == "return_altitude")
    assert ra["measured"]["return_altitude_m"] == pytest.approx(55.0)  # the changed parameter
    assert "Return needs GPS and a home position" in msg["return_available"]
    assert "no terminal" in msg["confirm"]
    assert "still not after 1 s" in msg["wait"]
    suite = ET.parse(junit2).getroot()
    assert suite.get("failures") == str(len(steps))
    assert all(c.find("failure") is not None for c in suite.findall("testcase"))
    # The checklist changed nothing: the parameter is still as we set it, and the sim's log shows
    # no parameter write and no command but requests for messages (reads).
    assert sim.param("RTL_RETURN_ALT") == pytest.approx(55.0)
    sent = sim.log_lines()[mark:]
    assert not [line for line in sent if line.startswith("param_set")], sent
    commands = {line.split()[1] for line in sent if line.startswith("cmd ")}
    assert commands <= READ_COMMANDS, commands


def test_stop_on_fail_and_text_output(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory(vehicle="mc")
    path = write(tmp_path, "stop.yaml", """name: Stops
stop_on_fail: true
steps:
  - armed: true
  - gps
""")
    proc = rtlctl("check", str(path), "--connect", sim.connect_url, "--timeout", "10")
    assert proc.returncode == 1, proc.stderr
    lines = proc.stdout.splitlines()
    assert any(line.startswith("✘  1. armed") for line in lines)
    assert any(line.startswith("!  2. gps") for line in lines)
    assert lines[-1] == "FAIL: Stops: 1 failed, 1 skipped of 2 steps"


def test_no_gps_sim(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory(vehicle="mc", no_gps=True)
    path = write(tmp_path, "gps.yaml", """steps:
  - gps: {min_fix: 3d}
  - return_available
  - return_altitude: {max_m: 100}
""")
    code, doc = check_json(path, sim.connect_url)
    assert code == 1
    assert [s["status"] for s in doc["steps"]] == ["fail", "fail", "fail"]


def test_no_rtl_sim_is_detected_from_its_mode_list(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    """A PX4 built without Return still reports its release and RTL parameters; only its
    AVAILABLE_MODES list gives it away. Offboard is listed, so the fallback step warns."""
    sim = sim_factory(vehicle="mc", no_rtl=True)
    path = write(tmp_path, "rtl.yaml", """steps:
  - return_available
  - return_available: {allow_fallback: false}
""")
    code, doc = check_json(path, sim.connect_url)
    assert code == 1
    fallback, strict = doc["steps"]
    for step in (fallback, strict):
        assert step["measured"]["has_return"] is False
        assert step["measured"]["evidence"] == "available_modes"
        assert "AVAILABLE_MODES does not list Return" in step["measured"]["return_basis"]
    assert fallback["status"] == "warn" and fallback["measured"]["offboard"] is True
    assert "offboard fallback can fly it" in fallback["message"]
    assert strict["status"] == "fail" and "requires the autopilot's own" in strict["message"]
    assert sim.state()["mode"] == "AUTO.LOITER"  # asking changed nothing


@pytest.mark.parametrize(("release", "evidence", "basis"), [
    ("1.16", "available_modes", "AVAILABLE_MODES lists Return"),
    ("1.13", "identity_and_params", "no AVAILABLE_MODES (protocol not supported); PX4 1.13"),
])
def test_return_available_names_its_evidence(
    sim_factory: SimFactory, tmp_path: Path, release: str, evidence: str, basis: str
) -> None:
    sim = sim_factory(vehicle="mc", px4_version=release)
    path = write(tmp_path, "rtl.yaml", "steps:\n  - return_available: {allow_fallback: false}\n")
    code, doc = check_json(path, sim.connect_url)
    (step,) = doc["steps"]
    assert code == 0 and step["status"] == "pass", step
    assert step["measured"]["evidence"] == evidence
    assert basis in step["measured"]["return_basis"] and basis in step["message"]


def test_params_apply_true_uploads(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory(vehicle="mc")
    path = write(tmp_path, "apply.yaml", f"""steps:
  - params: {{profile: {EXAMPLES / 'profiles' / 'default.yaml'}, apply: true}}
  - params: {EXAMPLES / 'profiles' / 'default.yaml'}
""")
    code, doc = check_json(path, sim.connect_url)
    assert code == 0, doc
    assert "applied default.yaml" in doc["steps"][0]["message"]
    assert sim.param("RTL_RETURN_ALT") == pytest.approx(40.0)


def test_params_apply_refused_changes_nothing(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    """`apply: true` goes through set-params' all-or-nothing path: one refusal, nothing kept."""
    sim = sim_factory(vehicle="mc")
    before = {n: sim.param(n) for n in ("RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY")}
    path = write(tmp_path, "apply.yaml", f"""steps:
  - params: {{profile: {EXAMPLES / 'profiles' / 'default.yaml'}, apply: true}}
""")
    assert sim.send("refuse-next-param RTL_LAND_DELAY").startswith("ok")
    code, doc = check_json(path, sim.connect_url)
    (step,) = doc["steps"]
    assert code == 1 and step["status"] == "fail", step
    assert "applying default.yaml failed" in step["message"], step["message"]
    assert {n: sim.param(n) for n in before} == before


def test_junit_unwritable_exit_2_before_connecting(tmp_path: Path) -> None:
    path = write(tmp_path, "x.yaml", "steps:\n  - gps\n")
    cases = [(Path("/proc/r.xml"), "not writable")] if Path("/proc/self").exists() else []
    for target, words in [*cases,  # /proc: not writable even for root
                          (tmp_path / "none" / "r.xml", "does not exist"),
                          (tmp_path, "is a directory")]:
        # No vehicle on port 9: exit 2 (not 3) shows the path was checked before connecting.
        proc = rtlctl("check", str(path), "--junit", str(target), "--connect",
                      "udpin://127.0.0.1:9", "--timeout", "0.5")
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in proc.stderr


def test_no_vehicle_exit_3(tmp_path: Path) -> None:
    path = write(tmp_path, "x.yaml", "steps:\n  - gps\n")
    proc = rtlctl("check", str(path), "--connect", "udpin://127.0.0.1:9", "--timeout", "0.5")
    assert proc.returncode == 3, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("name", ["preflight.yaml", "post-config.yaml"])
def test_example_checklists_as_written(
    sim_factory: SimFactory, name: str, tmp_path: Path
) -> None:
    sim = sim_factory(vehicle="mc")
    checklist = EXAMPLES / "checklists" / name
    before = rtlctl("check", str(checklist), "--yes", "--json", "--connect", sim.connect_url)
    assert before.returncode == 1  # the sim boots with PX4's values, not the profile's
    params = next(s for s in json.loads(before.stdout)["steps"] if s["type"] == "params")
    assert params["status"] == "fail"
    applied = rtlctl("set-params", str(EXAMPLES / "profiles" / "default.yaml"), "--yes",
                     "--connect", sim.connect_url)
    assert applied.returncode == 0, applied.stderr
    after = rtlctl("check", str(checklist), "--yes", "--junit", str(tmp_path / "r.xml"),
                   "--connect", sim.connect_url)
    assert after.returncode == 0, after.stdout + after.stderr
    assert after.stdout.splitlines()[-1].startswith("PASS: ")
    assert ET.parse(tmp_path / "r.xml").getroot().get("failures") == "0"


def test_field_check_script(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory(vehicle="mc")
    env = dict(os.environ)
    env["RTLCTL_CONNECT"] = sim.connect_url
    bindir = tmp_path / "bin"
    bindir.mkdir()
    shim = bindir / "rtlctl"
    shim.write_text(f"#!/bin/sh\nexec {sys.executable} -m rtlctl \"$@\"\n")
    shim.chmod(0o755)
    env["PATH"] = f"{bindir}{os.pathsep}{env.get('PATH', '')}"
    script = EXAMPLES / "field-check.sh"
    assert shutil.which("bash")
    proc = subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=180,
                          cwd=tmp_path, env=env)
    (reports,) = (tmp_path / "field-reports").iterdir()  # one folder per run, by default
    assert proc.returncode == 0, proc.stdout + proc.stderr + (reports / "check.log").read_text()
    assert proc.stdout.strip().splitlines() == [
        f"GO: profile applied and every preflight step passed (reports in field-reports/"
        f"{reports.name})"]
    assert proc.stderr == ""
    assert (reports / "preflight.txt").read_text().splitlines()[-1].startswith("PASS: ")
    assert ET.parse(reports / "preflight.xml").getroot().get("failures") == "0"
    assert (reports / "preflight.xml").stat().st_mode & 0o044  # readable by whoever files it
    # Break it: the verdict line and exit code follow the checklist and name the failed steps.
    assert sim.send("battery 30").startswith("ok")
    env["RTLCTL_REPORTS"] = str(tmp_path / "second")
    proc = subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=180,
                          cwd=tmp_path, env=env)
    assert proc.returncode == 1
    assert proc.stdout.strip().splitlines() == [
        f"NO-GO: preflight failed: battery (see {tmp_path / 'second'}/preflight.txt)"]
    suite = ET.parse(tmp_path / "second" / "preflight.xml").getroot()
    assert suite.get("failures") == "1"
    # No vehicle: exit 3 from set-params, one line naming the fix.
    env["RTLCTL_CONNECT"] = "udpin://127.0.0.1:9"
    proc = subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=180,
                          cwd=tmp_path, env=env)
    assert proc.returncode == 3
    (line,) = proc.stdout.strip().splitlines()
    assert line.startswith("NO-GO: profile not applied: no vehicle") and "RTLCTL_CONNECT" in line
