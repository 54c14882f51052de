"""PX4: the family rtlctl was built for. Every command on every airframe type it flies."""

from __future__ import annotations

from rtlctl.autopilots.base import ALL_COMMANDS, Autopilot, IntEncoding

MAV_AUTOPILOT_PX4 = 12

PX4 = Autopilot(
    family="PX4",
    mav_autopilot=MAV_AUTOPILOT_PX4,
    encoding=IntEncoding.BYTEWISE,
    supported={"mc": ALL_COMMANDS, "fw": ALL_COMMANDS, "vtol": ALL_COMMANDS,
               "other": ALL_COMMANDS},
)
