"""The ArduCopter 4.6.3 personality: the pieces `rtlctl sim --autopilot ardupilot` swaps in."""

from __future__ import annotations

from rtlctl.sim.ardupilot.autopilot import ArduCopterAutopilot
from rtlctl.sim.ardupilot.commands import ArduCommandHandler
from rtlctl.sim.ardupilot.params import ArduParamStore
from rtlctl.sim.ardupilot.telemetry import ArduMessageBuilder, ArduStreamSchedule
from rtlctl.sim.autopilot import Autopilot
from rtlctl.sim.config import SimConfig
from rtlctl.sim.params import ParamStore
from rtlctl.sim.personality import Log, Personality, Say


def arducopter(cfg: SimConfig) -> Personality:
    def autopilot(c: SimConfig, p: ParamStore, log: Log, say: Say) -> Autopilot:
        return ArduCopterAutopilot(c, p, log=log, say=say)

    major, minor, patch = cfg.release
    return Personality(
        label=f"ArduCopter {major}.{minor}.{patch}",
        heartbeat_on_mode_change=True,
        make_params=lambda c: ArduParamStore(c.sysid),
        make_autopilot=autopilot,
        make_builder=ArduMessageBuilder,
        make_schedule=ArduStreamSchedule,
        make_commands=ArduCommandHandler,
        ack_stray_mission_requests=True,
    )
