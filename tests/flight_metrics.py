"""Figures of one Return flight, computed the same way from a real PX4 recording (tests/data) and
from `rtlctl sim`'s own state: climb and descent rates, cruise speed and altitude, where a VTOL
back-transitions, how long each phase lasts. Only positions, speeds, the mode and the landed and
VTOL states are read, never a phase name: the sim's phases come from returnlogic, PX4's do not.
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Sample:
    t_s: float
    returning: bool  # in PX4's Return mode
    n_m: float
    e_m: float
    up_m: float
    ground_speed_m_s: float
    climb_m_s: float  # positive up
    landed: bool
    vtol: str  # "MC", "FW", "TO_MC", "TO_FW" or "" (not a VTOL)

    @property
    def distance_m(self) -> float:
        return math.hypot(self.n_m, self.e_m)


_PX4_VTOL = {"1": "TO_FW", "2": "TO_MC", "3": "MC", "4": "FW"}
_SIM_VTOL = {"TRANSITION_TO_FW": "TO_FW", "TRANSITION_TO_MC": "TO_MC", "MC": "MC", "FW": "FW"}


def px4_samples(path: Path) -> list[Sample]:
    with path.open() as f:
        return [
            Sample(
                t_s=float(r["t_s"]),
                returning=r["mode"] == "RTL",
                n_m=float(r["north_m"]),
                e_m=float(r["east_m"]),
                up_m=float(r["alt_rel_m"]),
                ground_speed_m_s=float(r["ground_speed_m_s"]),
                climb_m_s=-float(r["vz_down_m_s"]),
                landed=r["landed_state"] == "1",
                vtol=_PX4_VTOL.get(r["vtol_state"], ""),
            )
            for r in csv.DictReader(f)
        ]


def sim_sample(state: dict[str, Any]) -> Sample:
    return Sample(
        t_s=float(state["sim_time"]),
        returning=state["mode"] == "AUTO.RTL",
        n_m=float(state["n"]),
        e_m=float(state["e"]),
        up_m=float(state["up"]),
        ground_speed_m_s=float(state["ground_speed"]),
        climb_m_s=float(state["vu"]),
        landed=bool(state["landed"]),
        vtol=_SIM_VTOL.get(str(state["vtol_state"]), ""),
    )


def the_return(samples: Sequence[Sample]) -> list[Sample]:
    """From the first sample in Return to touchdown (or the end of the recording)."""
    i0 = next(i for i, s in enumerate(samples) if s.returning)
    out: list[Sample] = []
    for s in samples[i0:]:
        out.append(s)
        if s.landed:
            break
    return out


def _median(values: list[float], what: str) -> float:
    assert values, f"no samples for {what}"
    return statistics.median(values)


def _first(samples: Sequence[Sample], pred: Callable[[Sample], bool], what: str) -> Sample:
    s = next((s for s in samples if pred(s)), None)
    assert s is not None, f"never {what}"
    return s


def multicopter_figures(samples: Sequence[Sample], cruise_alt_m: float) -> dict[str, float]:
    """A quad's return: climb over the start, cruise home, straight down (RTL_LAND_DELAY 0)."""
    ret = the_return(samples)
    start = ret[0]
    d0, h0 = start.distance_m, start.up_m
    lo, hi = h0 + 0.3 * (cruise_alt_m - h0), h0 + 0.7 * (cruise_alt_m - h0)
    climbing = [s.climb_m_s for s in ret if lo <= s.up_m <= hi and s.distance_m > d0 - 5]
    at_alt = _first(ret, lambda s: s.up_m >= cruise_alt_m - 1.0, "at the return altitude")
    leg = [s for s in ret if 0.2 * d0 <= s.distance_m <= 0.8 * d0]
    home = _first(ret, lambda s: s.distance_m <= 3.0 and s.t_s > at_alt.t_s, "over home")
    fast = [-s.climb_m_s for s in ret if s.t_s > home.t_s and 15.0 <= s.up_m <= 0.9 * cruise_alt_m]
    slow = [-s.climb_m_s for s in ret if s.t_s > home.t_s and 1.0 <= s.up_m <= 4.0]
    touchdown = _first(ret, lambda s: s.landed, "landed")
    return {
        "climb_rate_m_s": _median(climbing, "the climb"),
        "cruise_alt_m": _median([s.up_m for s in leg], "the cruise"),
        "cruise_speed_m_s": _median([s.ground_speed_m_s for s in leg], "the cruise"),
        "descent_rate_m_s": _median(fast, "the descent"),
        "descent_rate_near_ground_m_s": _median(slow, "the last metres"),
        "climb_s": at_alt.t_s - start.t_s,
        "cruise_s": home.t_s - at_alt.t_s,
        "descent_s": touchdown.t_s - home.t_s,
    }


def _heading_home(ret: Sequence[Sample]) -> Sample:
    """The first sample from which the vehicle flies straight at home (its distance shrinks at
    90 % of its ground speed): a plane's turn towards home depends on the heading it had when
    Return began, which a start position does not fix."""
    for a, s, b in zip(ret, ret[1:], ret[2:], strict=False):
        closing = (a.distance_m - b.distance_m) / max(1e-6, b.t_s - a.t_s)
        if s.ground_speed_m_s > 3.0 and closing >= 0.9 * s.ground_speed_m_s:
            return s
    raise AssertionError("never flew straight at home")


def plane_figures(samples: Sequence[Sample], loiter_radius_m: float) -> dict[str, float]:
    """A plane's return: turn for home, fly there at the return altitude, then circle it
    (RTL_LAND_DELAY -1)."""
    ret = the_return(samples)
    start = ret[0]
    d0 = start.distance_m
    homeward = _heading_home(ret)
    circle = _first(ret, lambda s: s.distance_m <= 1.2 * loiter_radius_m, "at the loiter circle")
    circling = [s for s in ret if s.t_s >= circle.t_s + 15.0]
    leg = [s for s in ret if 0.3 * d0 <= s.distance_m <= 0.8 * d0]
    alt = _median([s.up_m for s in circling], "the circling")
    h0 = start.up_m
    top = _first(ret, lambda s: s.up_m >= alt - 1.0, "at the circling altitude")
    climbing = [s.climb_m_s for s in ret
                if s.t_s < top.t_s and h0 + 0.2 * (alt - h0) <= s.up_m <= h0 + 0.6 * (alt - h0)]
    return {
        "cruise_speed_m_s": _median([s.ground_speed_m_s for s in leg], "the return leg"),
        "climb_rate_m_s": _median(climbing, "the climb"),
        "circle_alt_m": alt,
        "circle_radius_m": _median([s.distance_m for s in circling], "the circling"),
        "circle_speed_m_s": _median([s.ground_speed_m_s for s in circling], "the circling"),
        "return_leg_s": circle.t_s - homeward.t_s,
    }


def vtol_figures(samples: Sequence[Sample], cruise_alt_m: float) -> dict[str, float]:
    """A VTOL's fixed-wing return: climb and cruise as a plane, come down towards
    RTL_DESCEND_ALT, back-transition short of home, land as a multicopter."""
    ret = the_return(samples)
    start = ret[0]
    h0 = start.up_m
    trans = _first(ret, lambda s: s.vtol == "TO_MC", "back-transitioning")
    mc = _first(ret, lambda s: s.vtol == "MC" and s.t_s >= trans.t_s, "in MC after it")
    touchdown = _first(ret, lambda s: s.landed, "landed")
    leg = [s for s in ret if s.vtol == "FW" and 150.0 <= s.distance_m <= 400.0]
    top = _first(ret, lambda s: s.up_m >= cruise_alt_m - 2.0, "at the return altitude")
    climbing = [s.climb_m_s for s in ret if s.vtol == "FW" and s.t_s < top.t_s
                and h0 + 0.2 * (cruise_alt_m - h0) <= s.up_m <= h0 + 0.6 * (cruise_alt_m - h0)]
    landing = [-s.climb_m_s for s in ret if s.t_s > mc.t_s and 10.0 <= s.up_m <= 25.0]
    return {
        "climb_rate_m_s": _median(climbing, "the FW climb"),
        "cruise_alt_m": _median([s.up_m for s in leg], "the FW cruise"),
        "cruise_speed_m_s": _median([s.ground_speed_m_s for s in leg], "the FW cruise"),
        "transition_alt_m": trans.up_m,
        "transition_distance_m": trans.distance_m,
        "descent_rate_m_s": _median(landing, "the MC landing"),
        "fw_return_s": trans.t_s - start.t_s,
        "mc_landing_s": touchdown.t_s - mc.t_s,
    }
