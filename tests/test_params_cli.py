"""set-params / get-params / diff end to end: the real CLI and MAVSDK against `rtlctl sim`.

Values are checked independently of rtlctl: with pymavlink on a second GCS port of the sim, or
with the sim's own `param NAME` control line.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SimFactory, SimProcess, wait_until
from tests.ports import free_udp_port

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[1]
PROFILES = REPO / "examples" / "profiles"
SEVEN = ("RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY", "RTL_MIN_DIST", "RTL_CONE_ANG",
         "COM_RC_OVERRIDE", "NAV_LOITER_RAD")
DEFAULT = {"RTL_RETURN_ALT": 40.0, "RTL_DESCEND_ALT": 15.0, "RTL_LAND_DELAY": 2.0,
           "RTL_MIN_DIST": 10.0, "RTL_CONE_ANG": 45, "COM_RC_OVERRIDE": 1,
           "NAV_LOITER_RAD": 80.0}
INT32 = {"RTL_CONE_ANG", "COM_RC_OVERRIDE", "COM_OBL_RC_ACT", "RTL_TYPE"}



def rtlctl(*args: str, timeout: float = 90, stdin: Any = subprocess.DEVNULL
           ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=stdin, cwd=str(REPO))


def pymavlink_params(port: int, names: Sequence[str], timeout_s: float = 20) -> dict[str, float]:
    """Read parameters with pymavlink, as a second ground station (not rtlctl's code)."""
    m: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250,
                                        source_component=190)
    try:
        assert m.wait_heartbeat(timeout=10) is not None
        out: dict[str, float] = {}
        deadline = time.monotonic() + timeout_s
        while len(out) < len(names) and time.monotonic() < deadline:
            for n in names:
                if n not in out:
                    m.mav.param_request_read_send(m.target_system, 1, n.encode(), -1)
            until = time.monotonic() + 0.3
            while time.monotonic() < until:
                msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.05)
                if msg is None or msg.param_id not in names:
                    continue
                if msg.param_type == 6:
                    out[msg.param_id] = struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
                else:
                    out[msg.param_id] = msg.param_value
        return out
    finally:
        m.close()


def sim_values(sim: SimProcess, names: Sequence[str] = SEVEN) -> dict[str, float]:
    return {n: sim.param(n) for n in names}


def close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-5 * max(1.0, abs(b))


def two_port_sim(sim_factory: SimFactory, **kw: Any) -> tuple[SimProcess, int]:
    ports = [free_udp_port(), free_udp_port()]
    return sim_factory(gcs_ports=ports, **kw), ports[1]


@pytest.mark.parametrize("profile", ["default.yaml", "quad.params", "quad.parm"])
def test_profile_in_each_format_is_applied_and_verified(sim_factory: SimFactory,
                                                        profile: str) -> None:
    sim, spare = two_port_sim(sim_factory)
    r = rtlctl("set-params", str(PROFILES / profile), "--yes", "--json",
               "--connect", sim.connect_url)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["ok"] and doc["result"] == "applied"
    outcomes = {p["name"]: p["outcome"] for p in doc["params"]}
    assert outcomes["RTL_RETURN_ALT"] == "written" and outcomes["RTL_CONE_ANG"] == "unchanged"
    got = pymavlink_params(spare, SEVEN)
    for name, want in DEFAULT.items():
        assert close(got[name], want), (name, got[name], want)


def test_every_class_of_bad_input_exits_2_and_touches_nothing(sim_factory: SimFactory,
                                                              tmp_path: Path) -> None:
    sim = sim_factory()
    before = sim_values(sim)
    wrong_type = tmp_path / "wrong.params"
    wrong_type.write_text("1\t1\tRTL_CONE_ANG\t45\t9\n1\t1\tRTL_RETURN_ALT\t50\t9\n")
    malformed = tmp_path / "bad.yaml"
    malformed.write_text("params:\n  RTL_RETURN_ALT: 50\n  RTL_CONE_ANG: [\n")
    cases: list[tuple[list[str], str]] = [
        (["--set", "RTL_RETURN_ALTT=50"], "did you mean RTL_RETURN_ALT"),
        ([str(wrong_type)], "INT32"),
        (["--return-alt", "-5"], "≥ 0"),
        (["--cone-angle", "30"], "0, 25, 45, 65, 80, 90"),
        (["--return-alt", "nan"], "nan"),
        (["--return-alt", "60m"], "60m"),
        (["--return-alt", "50", "--set", "RTL_LAND_DELAY="], "empty"),
        ([str(malformed)], "bad.yaml"),
        ([str(tmp_path / "missing.yaml")], "no such file"),
        (["--set", "NOT_A_PARAM_XY=1"], "unknown parameter"),
    ]
    mark = sim.mark()
    for args, needle in cases:
        r = rtlctl("set-params", *args, "--yes", "--connect", sim.connect_url, "--timeout", "5")
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, (args, r.stderr)
        assert needle in lines[0], (args, lines[0])
        assert "Traceback" not in r.stderr
    assert not [ln for ln in sim.log_lines()[mark:] if ln.startswith("param_set")]
    assert sim_values(sim) == before


def test_refused_parameter_rolls_everything_back(sim_factory: SimFactory) -> None:
    sim = sim_factory()
    before = sim_values(sim)
    assert sim.send("refuse-next-param RTL_LAND_DELAY").startswith("ok")
    r = rtlctl("set-params", str(PROFILES / "default.yaml"), "--yes", "--json",
               "--connect", sim.connect_url)
    assert r.returncode == 4, r.stderr
    doc = json.loads(r.stdout)
    assert doc["result"] == "rolled-back" and not doc["ok"]
    outcomes = {p["name"]: p["outcome"] for p in doc["params"]}
    assert outcomes["RTL_LAND_DELAY"] == "refused"
    assert outcomes["RTL_RETURN_ALT"] == "rolled-back"
    assert "RTL_LAND_DELAY" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert sim_values(sim) == before


def test_link_cut_mid_upload_is_reported_honestly(sim_factory: SimFactory) -> None:
    sim = sim_factory(latency_ms=150)
    before = sim_values(sim)
    mark = sim.mark()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "set-params", str(PROFILES / "default.yaml"), "--yes",
         "--json", "--connect", sim.connect_url, "--timeout", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        cwd=str(REPO))
    try:
        sim.wait_for(r"^param_set ", 30, since=mark)
        assert sim.send("cut-link 8").startswith("ok")
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 7, err
    doc = json.loads(out)
    assert doc["result"] == "link-lost" and not doc["ok"]
    assert "unknown" in doc["message"] and "known written" in doc["message"]
    sim.wait_for(r"^link restored", 60, since=mark)  # the link is back: check every claim
    now = sim_values(sim)
    for p in doc["params"]:
        if p["outcome"] == "written":
            assert close(now[p["name"]], p["new"])
        if p["outcome"] in ("not-written", "unchanged"):
            assert close(now[p["name"]], before[p["name"]])
    assert any(p["outcome"] == "unknown" for p in doc["params"])


def test_upload_verifies_through_30_percent_loss(sim_factory: SimFactory) -> None:
    sim = sim_factory(loss=0.3, seed=3)
    r = rtlctl("set-params", str(PROFILES / "default.yaml"), "--yes", "--connect",
               sim.connect_url, "--timeout", "10", timeout=120)
    assert r.returncode == 0, r.stderr
    for name, want in DEFAULT.items():
        assert close(sim.param(name), want)


@pytest.mark.parametrize(("fmt", "ext"), [("yaml", "yaml"), ("qgc", "params"),
                                          ("mavproxy", "parm")])
def test_export_round_trips_to_a_fresh_vehicle(sim_factory: SimFactory, tmp_path: Path,
                                               fmt: str, ext: str) -> None:
    a = sim_factory()
    r = rtlctl("set-params", "--return-alt", "37.3", "--descend-alt", "12.5", "--land-delay",
               "0.1", "--cone-angle", "65", "--min-dist", "7.25", "--loiter-radius", "95",
               "--set", "COM_RC_OVERRIDE=3", "--set", "NAV_ACC_RAD=1.7", "--yes",
               "--connect", a.connect_url)
    assert r.returncode == 0, r.stderr
    out = tmp_path / f"export.{ext}"
    r = rtlctl("get-params", "-o", str(out), "--format", fmt, "--connect", a.connect_url)
    assert r.returncode == 0, r.stderr
    exported = json.loads(rtlctl("get-params", "--json", "--connect", a.connect_url).stdout)
    b = sim_factory()
    r = rtlctl("set-params", str(out), "--yes", "--connect", b.connect_url)
    assert r.returncode == 0, r.stderr
    for p in exported["params"]:
        assert close(b.param(p["name"]), p["value"]), p
    assert rtlctl("diff", str(out), "--connect", b.connect_url).returncode == 0


def test_older_px4_without_rtl_loiter_rad_skips_or_fails_strict(sim_factory: SimFactory,
                                                                tmp_path: Path) -> None:
    sim = sim_factory(px4_version="1.11")
    profile = tmp_path / "p.yaml"
    profile.write_text("params:\n  RTL_RETURN_ALT: 45\n  RTL_LOITER_RAD: 90\n")
    before = sim.param("RTL_RETURN_ALT")
    r = rtlctl("set-params", str(profile), "--yes", "--strict", "--connect", sim.connect_url)
    assert r.returncode == 4, r.stderr
    assert "RTL_LOITER_RAD" in r.stderr and "--strict" in r.stderr
    assert sim.param("RTL_RETURN_ALT") == before
    r = rtlctl("set-params", str(profile), "--yes", "--json", "--connect", sim.connect_url)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert {p["name"]: p["outcome"] for p in doc["params"]} == {
        "RTL_RETURN_ALT": "written", "RTL_LOITER_RAD": "skipped"}
    assert any("RTL_LOITER_RAD" in w for w in doc["warnings"])
    assert sim.param("RTL_RETURN_ALT") == 45.0


def test_no_tty_without_yes_refuses_and_dry_run_writes_nothing(sim: SimProcess) -> None:
    before = sim_values(sim)
    r = rtlctl("set-params", "--return-alt", "55", "--connect", sim.connect_url)
    assert r.returncode == 2 and "--yes" in r.stderr
    r = rtlctl("set-params", "--return-alt", "55", "--dry-run", "--connect", sim.connect_url)
    assert r.returncode == 0, r.stderr
    assert "55" in r.stdout and "nothing was written" in r.stdout
    assert sim_values(sim) == before


def test_diff_exit_codes(sim: SimProcess) -> None:
    r = rtlctl("diff", str(PROFILES / "default.yaml"), "--json", "--connect", sim.connect_url)
    assert r.returncode == 1, r.stderr
    doc = json.loads(r.stdout)
    assert doc["differs"] is True
    status = {p["name"]: p["status"] for p in doc["params"]}
    assert status["RTL_RETURN_ALT"] == "differs" and status["RTL_CONE_ANG"] == "same"
    assert rtlctl("set-params", str(PROFILES / "default.yaml"), "--yes",
                  "--connect", sim.connect_url).returncode == 0
    r = rtlctl("diff", str(PROFILES / "default.yaml"), "--connect", sim.connect_url)
    assert r.returncode == 0, r.stdout + r.stderr


def test_get_params_table_and_json(sim: SimProcess) -> None:
    r = rtlctl("get-params", "--json", "--connect", sim.connect_url)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    rows = {p["name"]: p for p in doc["params"]}
    assert rows["RTL_RETURN_ALT"]["value"] == 30.0  # SIH quad boot value, not the default 60
    assert rows["RTL_RETURN_ALT"]["default"] == 60.0 and rows["RTL_RETURN_ALT"]["unit"] == "m"
    assert rows["RTL_CONE_ANG"]["type"] == "INT32" and rows["RTL_CONE_ANG"]["value"] == 45
    r = rtlctl("get-params", "--connect", sim.connect_url)
    assert r.returncode == 0 and "RTL_DESCEND_ALT" in r.stdout


class _Stream:
    """A pipe read on a thread as it comes, prompts without a newline included."""

    def __init__(self, pipe: Any) -> None:
        self._pipe = pipe
        self._chunks: list[str] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while chunk := self._pipe.read(1):
            with self._lock:
                self._chunks.append(chunk)

    def text(self) -> str:
        with self._lock:
            return "".join(self._chunks)

    def join(self) -> None:
        self._thread.join(timeout=30)


@pytest.mark.parametrize(("answer", "code"), [("n", 4), ("y", 0)])
def test_confirmation_on_a_terminal(sim: SimProcess, answer: str, code: int) -> None:
    import pty

    before = sim.param("RTL_RETURN_ALT")
    controller, terminal = pty.openpty()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "rtlctl", "set-params", "--return-alt", "52",
             "--connect", sim.connect_url],
            stdin=terminal, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd=str(REPO))
        asked = _Stream(proc.stderr)
        wait_until(lambda: "to the vehicle?" in asked.text() or proc.poll() is not None, 120,
                   what="the confirmation question")
        os.write(controller, f"{answer}\n".encode())
        proc.wait(timeout=60)
        asked.join()
        out, err = proc.stdout.read() if proc.stdout else "", asked.text()
    finally:
        os.close(controller)
        os.close(terminal)
    assert proc.returncode == code, err
    assert "RTL_RETURN_ALT" in out  # the change table came first
    assert sim.param("RTL_RETURN_ALT") == (before if code else 52.0)
