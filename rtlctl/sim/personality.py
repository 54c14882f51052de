"""Which autopilot the sim is: the parts that differ between PX4 and ArduCopter, chosen once.

The simulator's loop, links, flight model and control channel are shared; a personality only
builds the autopilot-specific pieces (parameter store, autopilot logic, message builder, stream
schedule, command handler) and says how the autopilot announces itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.commands import CommandHandler
from rtlctl.sim.config import SimConfig
from rtlctl.sim.params import ParamStore
from rtlctl.sim.telemetry import MessageBuilder, StreamSchedule

Log = Callable[[str], None]
Say = Callable[[str, int], None]


@dataclass(frozen=True)
class Personality:
    label: str  # "PX4 1.16", "ArduCopter 4.6.3": the startup line names it
    heartbeat_on_mode_change: bool  # ArduPilot sends an extra HEARTBEAT on every mode change
    make_params: Callable[[SimConfig], ParamStore]
    make_autopilot: Callable[[SimConfig, ParamStore, Log, Say], Autopilot]
    make_builder: Callable[[Autopilot, ParamStore], MessageBuilder]
    make_schedule: Callable[[float], StreamSchedule]
    make_commands: Callable[..., CommandHandler]


def _px4(cfg: SimConfig) -> Personality:
    def autopilot(c: SimConfig, p: ParamStore, log: Log, say: Say) -> Autopilot:
        return Autopilot(c, p, log=log, say=say)

    return Personality(
        label=f"PX4 {cfg.px4_version}",
        heartbeat_on_mode_change=False,
        make_params=lambda c: ParamStore(c.vehicle, c.sysid, c.params_file, c.px4_version),
        make_autopilot=autopilot,
        make_builder=MessageBuilder,
        make_schedule=StreamSchedule,
        make_commands=CommandHandler,
    )


def personality_for(cfg: SimConfig) -> Personality:
    if cfg.autopilot == "ardupilot":
        from rtlctl.sim.ardupilot.personality import arducopter

        return arducopter(cfg)
    return _px4(cfg)
