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
    # ArduPilot answers a MISSION_REQUEST outside a transfer with MISSION_ACK INVALID_SEQUENCE
    # (measured on ArduCopter 4.5.7 SITL); PX4 ignores it
    ack_stray_mission_requests: bool = False
