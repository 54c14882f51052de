"""The PX4 standard VTOL's Return from fixed-wing flight, watched to touchdown. It stands in
for the SIH airplane, which this build cannot launch (docs/sitl.md): in a runway takeoff
(RWTO_TKOFF 1) it never rolls and disarms; launched by hand (RWTO_TKOFF 0, FW_LAUN_DETCN_ON 0)
it leaves the ground at about 5.5 m/s, climbs at 0.2 m/s to a few metres and settles back
("Landing detected") as soon as it is sent anywhere, so a Return from it lands 170 m out."""

from __future__ import annotations

import json
import math
import time

import pytest

from tests.sitl.conftest import Autopilots, explain, rtlctl
from tests.sitl.flying import px4_vtol_fixed_wing_out
from tests.sitl.gcs import north_east_m

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(900)]


def test_vtol_return_from_fixed_wing_flight_to_touchdown(autopilots: Autopilots) -> None:
    ap = autopilots.px4("standard_vtol", params={"RTL_RETURN_ALT": 40, "RTL_DESCEND_ALT": 15})
    gcs = autopilots.gcs(ap)
    home = px4_vtol_fixed_wing_out(gcs, 500, 40)
    t0 = time.monotonic()
    proc = rtlctl(ap, "return", "--watch", "--yes", "--json", timeout_s=800)
    assert proc.returncode == 0, explain(proc, ap)
    events = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert events[0]["event"] == "start" and "TRANSITION" in events[0]["phases"], events[0]
    assert events[-1]["event"] == "summary" and events[-1]["final_phase"] == "LANDED"
    gcs.wait_disarmed(60)
    end = gcs.track_since(t0)[-1]
    n, e = north_east_m(home[0], home[1], end.lat_deg, end.lon_deg)
    assert math.hypot(n, e) < 10 and end.rel_alt_m < 1.0, end

