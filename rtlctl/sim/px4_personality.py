"""The PX4 personality: the sim's default autopilot."""

from __future__ import annotations

from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.commands import CommandHandler
from rtlctl.sim.config import SimConfig
from rtlctl.sim.params import ParamStore
from rtlctl.sim.personality import Log, Personality, Say
from rtlctl.sim.telemetry import MessageBuilder, StreamSchedule


def px4(cfg: SimConfig) -> Personality:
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
