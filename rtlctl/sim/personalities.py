"""The sim's autopilot families, by the name `rtlctl sim --autopilot` takes.

A new family is one module with its personality, named here.
"""

from __future__ import annotations

from collections.abc import Callable

from rtlctl.sim.ardupilot.personality import arducopter
from rtlctl.sim.config import SimConfig
from rtlctl.sim.personality import Personality
from rtlctl.sim.px4_personality import px4

_FAMILIES: dict[str, Callable[[SimConfig], Personality]] = {"px4": px4, "ardupilot": arducopter}


def personality_for(cfg: SimConfig) -> Personality:
    return _FAMILIES.get(cfg.autopilot, px4)(cfg)
