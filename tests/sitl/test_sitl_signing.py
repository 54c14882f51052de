"""MAVLink signing against real autopilots: PX4 main and ArduCopter 4.5.7 check signatures in
their own C++ (the mavlink library's), so this is where rtlctl's signer — inline in MAVSDK's
socket calls, on the native path's thread and in the Python relay alike — meets implementations
that are not its own reference."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.sitl.autopilots import REPO, Autopilot
from tests.sitl.conftest import Autopilots, explain, rtlctl_env

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(400)]

PASSPHRASE = "sitl crew signing passphrase"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
SIGNING = 11


def run(ap: Autopilot, state: Path, *args: str, carrier: str = "inline",
        timeout_s: float = 120) -> subprocess.CompletedProcess[str]:
    """`carrier`: what carries the signed link (status's "relay"; tests/test_signing_sim.py)."""
    env = {k: v for k, v in rtlctl_env().items() if not k.startswith("RTLCTL_SIGNING")}
    env["XDG_STATE_HOME"] = str(state)
    env["RTLCTL_SIGNING_NATIVE"] = "0" if carrier == "python" else "1"
    env["RTLCTL_SIGNING_INLINE"] = "1" if carrier == "inline" else "0"
    return subprocess.run([sys.executable, "-m", "rtlctl", *args, "--connect", ap.connect],
                          capture_output=True, text=True, timeout=timeout_s,
                          stdin=subprocess.DEVNULL, cwd=str(REPO), env=env)


# the return altitude as `status` shows it: PX4 in metres, ArduCopter in centimetres
RETURN_ALT = {"px4": ("RTL_RETURN_ALT", 1), "arducopter": ("RTL_ALT", 100)}


@pytest.mark.parametrize("kind", ["px4", "arducopter"])
def test_signing_setup_then_only_signed_commands_count(
        autopilots: Autopilots, tmp_path: Path, kind: str) -> None:
    ap = autopilots.px4("quadx") if kind == "px4" else autopilots.arducopter()
    name, scale = RETURN_ALT[kind]
    key_file = tmp_path / "crew.key"
    key_file.write_text(PASSPHRASE + "\n")
    key_file.chmod(0o600)
    state = tmp_path / "state"
    keyed = ("--signing-key-file", str(key_file))

    setup = run(ap, state, "signing", "setup", "--key-file", str(key_file), "--yes")
    assert setup.returncode == 0, explain(setup, ap)  # the signed read answered

    unsigned = run(ap, state, "set-params", "--return-alt", "33", "--yes")
    assert unsigned.returncode == SIGNING, explain(unsigned, ap)
    assert "pass --signing-key" in unsigned.stderr and "Traceback" not in unsigned.stderr

    for carrier, alt_m in (("inline", 34), ("native", 36), ("python", 35)):
        wrote = run(ap, state, "set-params", "--return-alt", str(alt_m), "--yes", *keyed,
                    carrier=carrier)
        assert wrote.returncode == 0, explain(wrote, ap)
        status = run(ap, state, "status", "--json", *keyed, carrier=carrier)
        assert status.returncode == 0, explain(status, ap)
        report = json.loads(status.stdout)
        assert report["rtl_params"][name]["value"] == alt_m * scale, report["rtl_params"]
        signing = report["signing"]
        assert signing["relay"] == carrier, signing
        assert signing["accepted"] > 0 and signing["dropped_bad_signature"] == 0, signing

    disable = run(ap, state, "signing", "disable", "--yes", *keyed)
    assert disable.returncode == 0, explain(disable, ap)  # an unsigned read answered
    after = run(ap, state, "status", "--json")
    assert after.returncode == 0, explain(after, ap)
    assert json.loads(after.stdout)["rtl_params"][name]["value"] == 35 * scale
    for proc in (setup, unsigned, disable, after):
        assert PASSPHRASE not in proc.stdout + proc.stderr
        assert KEY.hex() not in proc.stdout + proc.stderr
