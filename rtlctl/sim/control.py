"""The fault hooks and test probes: one text line in, one text line out.

The same lines work typed on a running `rtlctl sim`'s stdin and through
`Simulator.control(line)`, so a test and a person poke the vehicle the same way. Replies start
with `ok`, `error`, `param ` or `{` (JSON), never with a log-line prefix.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

from rtlctl.sim.missions import CONTROL_COMMANDS as MISSION_COMMANDS
from rtlctl.sim.missions import CONTROL_HELP as MISSION_HELP
from rtlctl.sim.missions import run_control as run_mission_control

if TYPE_CHECKING:
    from rtlctl.sim.simulator import Simulator

HELP = (
    "commands: sticks | cut-link SECONDS | battery-critical | battery PERCENT | "
    "gps FIX SATS HDOP | refuse-next-param [NAME] | lie-next-param [NAME] [STORED] | "
    "hold-next-param [NAME] | release-params | clear-home | no-land | pause | resume | state | "
    "param NAME [VALUE] | stats | help | " + MISSION_HELP
)


def _num(text: str, low: float = -3.4e38, high: float = 3.4e38) -> float:
    """A finite number within [low, high] (default: what a float32 parameter holds)."""
    value = float(text)
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(text)
    return value


def _int(text: str, low: int, high: int) -> int:
    """ASCII digits within [low, high]: the value goes into a packed MAVLink field."""
    t = text.strip().lstrip("+")
    if not (t.isascii() and t.lstrip("-").isdigit() and len(t) <= 12 and low <= int(t) <= high):
        raise ValueError(text)
    return int(t)


def run_control(sim: Simulator, line: str) -> str:
    words = line.strip().split()
    if not words:
        return "error empty command; " + HELP
    cmd, args = words[0].lower(), words[1:]
    ap = sim.ap
    try:
        if cmd == "sticks":
            outcome = ap.sticks()
            sim.log(f"sticks -> {outcome}")
            return f"ok sticks -> {outcome}"
        if cmd == "cut-link":
            seconds = _num(args[0]) if args else 5.0
            sim.cut_link(seconds)
            return f"ok cut-link {seconds:g}"
        if cmd == "battery-critical":
            outcome = ap.battery_critical()
            sim.log(f"battery-critical -> {outcome}")
            return f"ok battery-critical -> {outcome}"
        if cmd == "battery":
            pct = _num(args[0])
            ap.set_battery(pct)
            return f"ok battery {ap.battery_pct:g}"
        if cmd == "gps":
            fix, sats, hdop = _int(args[0], 0, 8), _int(args[1], 0, 255), _num(args[2], 0, 100)
            if sim.cfg.no_gps:
                return "error gps: started with --no-gps"
            ap.gps.fix_type, ap.gps.satellites, ap.gps.hdop = fix, sats, hdop
            return f"ok gps {fix} {sats} {hdop:g}"
        if cmd == "refuse-next-param":
            name = args[0] if args else None
            sim.params.refuse_next(name)
            return f"ok refuse-next-param {name or 'any'}"
        if cmd == "hold-next-param":  # the next PARAM_SET and all after it wait for release
            hold_name = args[0] if args and args[0] not in ("*", "any") else None
            sim.hold_next_param(hold_name)
            return f"ok hold-next-param {hold_name or 'any'}"
        if cmd == "release-params":
            return f"ok release-params {sim.release_params()}"
        if cmd == "no-land":
            ap.land_available = False  # a firmware without Land: NAV_LAND / AUTO.LAND refused
            return "ok no-land"
        if cmd == "lie-next-param":
            lie = getattr(sim.params, "lie_next", None)
            if lie is None:
                return "error lie-next-param: only with --autopilot ardupilot"
            name = args[0] if args and args[0] not in ("*", "any") else None
            stored = _num(args[1]) if len(args) > 1 else None
            lie(name, stored)
            kept = "its old value" if stored is None else f"{stored:g}"
            return f"ok lie-next-param {name or 'any'} (keeps {kept})"
        if cmd in ("pause", "resume"):  # a test waits on an event, not on a race with the clock
            sim.paused = cmd == "pause"
            sim.log(f"clock {'paused' if sim.paused else 'resumed'}")
            return f"ok {cmd}"
        if cmd == "clear-home":
            ap.home.valid = False
            return "ok clear-home"
        if cmd == "state":
            state = ap.state_dict()
            state["crashed"] = sim.crashed
            return json.dumps(state, separators=(",", ":"))
        if cmd == "stats":
            return json.dumps(sim.stats(), separators=(",", ":"))
        if cmd == "param":
            name = args[0]
            if name not in sim.params:
                return f"error unknown parameter {name}"
            if len(args) > 1:
                int32 = sim.params.ptype(name).value == "INT32"
                sim.params.set(name, _num(args[1], -(2**31), 2**31 - 1) if int32 else _num(args[1]))
            return f"param {name} {sim.params.format(name)}"
        if cmd in MISSION_COMMANDS:
            return run_mission_control(sim.missions, cmd, args)
        if cmd == "help":
            return "ok " + HELP
    except (IndexError, ValueError):
        return f"error bad arguments for {cmd!r}; {HELP}"
    return f"error unknown command {cmd!r}; {HELP}"
