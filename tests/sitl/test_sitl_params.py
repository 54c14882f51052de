"""set-params, get-params and diff against the real PX4 main and ArduCopter 4.5.7: what rtlctl
says it wrote is what an independent pymavlink read on the other link finds, exactly."""

from __future__ import annotations

import json
import re
import struct
import time
from pathlib import Path

import pytest

from tests.sitl.autopilots import Autopilot
from tests.sitl.conftest import Autopilots, explain, interrupt, rtlctl, rtlctl_popen
from tests.sitl.gcs import Gcs

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(400)]

REAL32, INT32 = 9, 6
PX4_WANTED = {"RTL_RETURN_ALT": (42.5, REAL32), "RTL_DESCEND_ALT": (12.25, REAL32),
              "RTL_LAND_DELAY": (3.5, REAL32), "RTL_MIN_DIST": (7.75, REAL32),
              "RTL_CONE_ANG": (25, INT32)}
# neutral keys → ArduCopter 4.5 names and units (cm, ms), each stored in its own width
AC_PROFILE = {"return_alt_m": 23.5, "land_delay_s": 2.5, "climb_min_m": 4, "cone_slope": 2.5}
AC_WANTED = {"RTL_ALT": 2350, "RTL_LOIT_TIME": 2500, "RTL_CLIMB_MIN": 400,
             "RTL_CONE_SLOPE": 2.5}


def decoded(ap: Autopilot, value: float, param_type: int) -> float:
    """The value a PARAM_VALUE carries, in the autopilot's own integer encoding."""
    if param_type in (REAL32, 10):
        return value
    if ap.kind == "px4":  # bytewise: the int's bits in the float field
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return float(int(value))  # ArduPilot: a C cast


def px4_profile(tmp_path: Path, values: dict[str, tuple[float, int]]) -> Path:
    lines = ["format: rtlctl-profile/1", "params: {}", "px4:"]
    lines += [f"  {name}: {value:g}" for name, (value, _t) in values.items()]
    path = tmp_path / "px4.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def read_all(gcs: Gcs, ap: Autopilot, names: list[str]) -> dict[str, tuple[float, int]]:
    out = {}
    for name in names:
        value, ptype = gcs.read_param(name)
        out[name] = (decoded(ap, value, ptype), ptype)
    return out


def test_px4_set_params_exact_on_the_other_link(autopilots: Autopilots, tmp_path: Path) -> None:
    ap = autopilots.px4("quadx")
    gcs = autopilots.gcs(ap)
    proc = rtlctl(ap, "set-params", str(px4_profile(tmp_path, PX4_WANTED)), "--yes", "--json")
    assert proc.returncode == 0, explain(proc, ap)
    report = json.loads(proc.stdout)
    assert report, proc.stdout
    seen = read_all(gcs, ap, list(PX4_WANTED))
    for name, (value, ptype) in PX4_WANTED.items():
        assert seen[name] == (struct.unpack("<f", struct.pack("<f", value))[0], ptype), name


def test_arducopter_set_params_exact_on_the_other_link(autopilots: Autopilots,
                                                       tmp_path: Path) -> None:
    ap = autopilots.arducopter()
    gcs = autopilots.gcs(ap)
    profile = tmp_path / "ac.yaml"
    profile.write_text("params:\n" + "".join(f"  {k}: {v:g}\n" for k, v in AC_PROFILE.items()))
    proc = rtlctl(ap, "set-params", str(profile), "--yes")
    assert proc.returncode == 0, explain(proc, ap)
    for name, value in AC_WANTED.items():
        got, _ptype = gcs.read_param(name)
        assert decoded(ap, got, _ptype) == pytest.approx(value, rel=1e-6), name


@pytest.mark.parametrize("kind", ["px4", "arducopter"])
def test_get_params_then_diff_round_trip(autopilots: Autopilots, tmp_path: Path,
                                         kind: str) -> None:
    """get-params -o FILE, then diff FILE: the same (exit 0); one parameter changed from the
    other link: diff names it (exit 1); set-params FILE puts it back, exactly."""
    ap = autopilots.px4("quadx") if kind == "px4" else autopilots.arducopter()
    gcs = autopilots.gcs(ap)
    saved = tmp_path / "saved.params"
    proc = rtlctl(ap, "get-params", "-o", str(saved))
    assert proc.returncode == 0, explain(proc, ap)
    assert saved.is_file() and saved.stat().st_size > 0
    same = rtlctl(ap, "diff", str(saved))
    assert same.returncode == 0, explain(same, ap)
    name, ptype, value = (("RTL_RETURN_ALT", REAL32, 77.0) if kind == "px4"
                          else ("RTL_ALT", INT32, 7700))
    before = gcs.read_param(name)
    gcs.set_param(name, value, ptype)
    differs = rtlctl(ap, "diff", str(saved), "--json")
    assert differs.returncode == 1, explain(differs, ap)
    assert name in differs.stdout
    back = rtlctl(ap, "set-params", str(saved), "--yes")
    assert back.returncode == 0, explain(back, ap)
    assert gcs.read_param(name) == before
    assert rtlctl(ap, "diff", str(saved)).returncode == 0


def test_px4_ctrl_c_in_the_middle_of_set_params(autopilots: Autopilots, tmp_path: Path) -> None:
    """Ctrl-C the moment the vehicle announces the first new value (PX4 echoes every change on
    every link): afterwards the vehicle holds either every old value or every new one, and
    rtlctl's last words say which."""
    ap = autopilots.px4("quadx")
    gcs = autopilots.gcs(ap)
    names = list(PX4_WANTED)
    old = read_all(gcs, ap, names)
    proc = rtlctl_popen(ap, "set-params", str(px4_profile(tmp_path, PX4_WANTED)), "--yes")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        echo = gcs.last("PARAM_VALUE")
        if echo is not None and echo.param_id in PX4_WANTED and any(
                abs(echo.param_value - v) < 1e-6 for v, t in PX4_WANTED.values() if t == REAL32):
            break
        time.sleep(0.001)
    code, _out, err = interrupt(proc)
    now = read_all(gcs, ap, names)
    new = {n: (struct.unpack("<f", struct.pack("<f", v))[0], t) for n, (v, t) in
           PX4_WANTED.items()}
    assert now in (old, new), f"partly written after Ctrl-C: {now}\nstderr: {err}"
    if code == 0:
        assert now == new
    else:
        assert code == 130, err
        said = err.strip().splitlines()[-1] if err.strip() else ""
        if now == new:
            assert re.search(r"written|complete|applied", said), said
        else:
            assert re.search(r"rolled back|restored|unchanged|nothing was written", said), said
