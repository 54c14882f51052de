"""Two real PX4 instances on one link (both API links sending to one port, as a fleet's radio
does): `status --all` sees both, `return --watch --all --separation 5` brings both home
stacked at least 5 m apart and lands them."""

from __future__ import annotations

import json
import time

import pytest

from tests.sitl.conftest import Autopilots, explain, rtlctl
from tests.sitl.flying import flown, px4_fly_out
from tests.sitl.test_sitl_return import PX4_QUICK

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(900)]


def test_status_all_and_return_all_with_separation(autopilots: Autopilots) -> None:
    a = autopilots.px4("quadx", params=PX4_QUICK)
    b = autopilots.px4("quadx", params=PX4_QUICK, api_port=a.api_port)
    ga, gb = autopilots.gcs(a), autopilots.gcs(b)
    status = rtlctl(a, "status", "--all", "--json")
    assert status.returncode == 0, explain(status, a)
    docs = json.loads(status.stdout)
    assert sorted(d["vehicle"]["sysid"] for d in docs) == sorted([a.sysid, b.sysid]), docs
    home_a = px4_fly_out(ga, 40, 0, 10)
    home_b = px4_fly_out(gb, 0, 40, 10)
    t0 = time.monotonic()
    proc = rtlctl(a, "return", "--watch", "--all", "--separation", "5", "--yes", "--json",
                  timeout_s=800)
    assert proc.returncode == 0, explain(proc, a)
    ga.wait_disarmed(120)
    gb.wait_disarmed(120)
    fa = flown(ga.track_since(t0), home_a, (40, 0), (0, 0))
    fb = flown(gb.track_since(t0), home_b, (0, 40), (0, 0))
    assert abs(fa.cruise_alt_m - fb.cruise_alt_m) >= 5 - 0.5, (fa, fb)
    for f in (fa, fb):
        assert abs(f.end_north_m) < 3 and abs(f.end_east_m) < 3 and f.end_alt_m < 1, f
