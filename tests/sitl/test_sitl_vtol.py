"""The PX4 standard VTOL's Return from fixed-wing flight, watched to touchdown; the SIH
airplane's Return to its circling end (see docs/sitl.md for how it is launched)."""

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
