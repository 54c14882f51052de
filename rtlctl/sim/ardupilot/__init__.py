"""ArduCopter 4.6.3's personality for `rtlctl sim --autopilot ardupilot`.

The PX4 sim's machinery (flight model, links, streams, control channel) is reused; what differs
lives here: its parameter table and C-cast encoding, its mode numbers and mode rules, its RTL
(flown with `rtlctl.core.arducopter_rtl`), its command results, and streams that stay silent until a
ground station asks (ardupilot-reference.md).
"""
