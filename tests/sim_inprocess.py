"""The simulated PX4 in-process: the autopilot and its command handler on fixed simulated
steps, no sockets (for tests that fly many cases quickly)."""

from __future__ import annotations

from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.commands import CommandHandler
from rtlctl.sim.config import SimConfig
from rtlctl.sim.params import ParamStore


def in_process_px4(
    vehicle: str, release: str, start: tuple[float, float, float], **params: float
) -> tuple[Autopilot, CommandHandler, ParamStore, list[str]]:
    """(autopilot, command handler, parameter store, the STATUSTEXTs it says)."""
    cfg = SimConfig(vehicle=vehicle, start=start, px4_version=release)
    store = ParamStore(vehicle, 1, None, release)
    for name, value in params.items():
        store.set(name, value)
    texts: list[str] = []
    ap = Autopilot(cfg, store, log=lambda _line: None, say=lambda text, _sev: texts.append(text))
    handler = CommandHandler(ap, send_message=lambda _m: True, set_interval=lambda _m, _i: True)
    return ap, handler, store, texts
