"""`rtlctl rally set|get|clear` on PX4 main and ArduCopter 4.5.7; what the vehicle holds is
read by a plain pymavlink mission download on the other link."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.mission_raw_gcs import RawGcs
from tests.sitl.conftest import Autopilots, explain, rtlctl
from tests.sitl.gcs import north_east_m

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(400)]

RALLY = 2
POINTS = [(50.0, 0.0, 20.0), (-30.0, 40.0, 25.0)]  # north, east, up from home
HOME = (47.397742, 8.545594)  # both SITLs' default home


@pytest.mark.parametrize("kind", ["px4", "arducopter"])
def test_rally_set_get_clear(autopilots: Autopilots, tmp_path: Path, kind: str) -> None:
    ap = autopilots.px4("quadx") if kind == "px4" else autopilots.arducopter()
    rally = tmp_path / "rally.yaml"
    rally.write_text("points:\n" + "".join(
        f"  - {{north_m: {n:g}, east_m: {e:g}, up_m: {u:g}}}\n" for n, e, u in POINTS))
    stored = rtlctl(ap, "rally", "set", str(rally), "--yes")
    assert stored.returncode == 0, explain(stored, ap)
    with RawGcs(ap.gcs_port) as raw:
        items = raw.download(RALLY)
    assert len(items) == len(POINTS)
    for item, (n, e, u) in zip(items, POINTS, strict=True):
        got_n, got_e = north_east_m(HOME[0], HOME[1], item.x / 1e7, item.y / 1e7)
        assert math.hypot(got_n - n, got_e - e) < 0.5, (item, n, e)
        assert item.z == pytest.approx(u, abs=0.01) and item.frame in (3, 6), item
    got = rtlctl(ap, "rally", "get", "--json")
    assert got.returncode == 0, explain(got, ap)
    assert len(json.loads(got.stdout)["points"]) == len(POINTS), got.stdout
    cleared = rtlctl(ap, "rally", "clear", "--yes")
    assert cleared.returncode == 0, explain(cleared, ap)
    with RawGcs(ap.gcs_port) as raw:
        assert raw.download(RALLY) == []
