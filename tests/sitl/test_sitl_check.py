"""`rtlctl check` (the preflight checklist of examples/) on a real autopilot on the ground, after
`set-params` of the profile it checks: every step passes, as on a plain `rtlctl sim`."""

from __future__ import annotations

import json

import pytest

from tests.sitl.autopilots import REPO
from tests.sitl.conftest import Autopilots, explain, rtlctl

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(400)]

PROFILE = REPO / "examples" / "profiles" / "default.yaml"
PREFLIGHT = REPO / "examples" / "checklists" / "preflight.yaml"
# SIH's simulated battery drains to SIM_BAT_MIN_PCT (50 % by default) within a minute; the
# checklist wants a charged battery (80 %), as a crew's vehicle has before takeoff.
PX4_CHARGED: dict[str, float] = {"SIM_BAT_MIN_PCT": 95}


@pytest.mark.parametrize("kind", ["px4", "arducopter"])
def test_preflight_checklist_passes_on_the_ground(autopilots: Autopilots, kind: str) -> None:
    ap = autopilots.px4("quadx", params=PX4_CHARGED) if kind == "px4" else autopilots.arducopter()
    applied = rtlctl(ap, "set-params", str(PROFILE), "--yes")
    assert applied.returncode == 0, explain(applied, ap)
    proc = rtlctl(ap, "check", str(PREFLIGHT), "--yes", "--json", timeout_s=200)
    assert proc.returncode == 0, explain(proc, ap)
    doc = json.loads(proc.stdout)
    assert "Traceback" not in proc.stderr
    counts = doc["counts"]
    assert doc["status"] == "pass" and counts["fail"] == 0 and counts["skipped"] == 0, doc
    assert counts["pass"] + counts["warn"] == 10, doc  # a warning: a parameter PX4 main lacks


def test_preflight_checklist_fails_when_the_profile_is_not_on_the_vehicle(
        autopilots: Autopilots) -> None:
    """The same checklist on a PX4 that never got the profile: the Return-parameters step fails
    (exit 1), the rest still run."""
    ap = autopilots.px4("quadx", params=PX4_CHARGED)
    proc = rtlctl(ap, "check", str(PREFLIGHT), "--yes", "--json", timeout_s=200)
    assert proc.returncode == 1, explain(proc, ap)
    assert "Return parameters" in proc.stdout
