"""Steps decided from one telemetry snapshot: gps, home, battery, link, mode, armed.

Pure: a Snapshot in, an Outcome out. A threshold that cannot be measured (the vehicle never sent
the value) fails: a checklist passes only on what it saw.
"""

from __future__ import annotations

from typing import Any

from rtlctl.base.snapshot import Snapshot, fix_name
from rtlctl.checklist.model import (
    ArmedStep,
    BatteryStep,
    GpsStep,
    HomeStep,
    LinkStep,
    ModeStep,
)
from rtlctl.checklist.result import Outcome, outcome
from rtlctl.core.returnlogic import haversine_m


def _g(x: float) -> str:
    return f"{x:.1f}".rstrip("0").rstrip(".") if abs(x) < 1e6 else f"{x:g}"


def check_gps(step: GpsStep, snap: Snapshot) -> Outcome:
    fails: list[str] = []
    exp: dict[str, Any] = {}
    exp_txt: list[str] = []
    fix, sats, hdop = snap.gps_fix_type, snap.satellites, snap.hdop
    if step.min_fix is not None:
        exp["min_fix"] = step.min_fix.value
        exp_txt.append(f"fix ≥ {step.min_fix.value.upper()}")
        if fix < step.min_fix.min_fix_type:
            fails.append(f"{fix_name(fix)}, needs {step.min_fix.value.upper()}")
    if step.min_satellites is not None:
        exp["min_satellites"] = step.min_satellites
        exp_txt.append(f"≥ {step.min_satellites} satellites")
        if sats < step.min_satellites:
            fails.append(f"{sats} satellites, needs {step.min_satellites}")
    if step.max_hdop is not None:
        exp["max_hdop"] = step.max_hdop
        exp_txt.append(f"HDOP ≤ {_g(step.max_hdop)}")
        if hdop is None:
            fails.append("HDOP not reported by the vehicle")
        elif hdop > step.max_hdop:
            fails.append(f"HDOP {hdop:.2f}, needs ≤ {_g(step.max_hdop)}")
    measured = {
        "fix_type": fix,
        "fix": fix_name(fix),
        "satellites": sats,
        "hdop": None if hdop is None else round(hdop, 2),
    }
    hdop_txt = "HDOP —" if hdop is None else f"HDOP {hdop:.2f}"
    return outcome(
        fails, measured, exp, f"{fix_name(fix)}, {sats} satellites, {hdop_txt}", ", ".join(exp_txt)
    )


def home_distance_m(snap: Snapshot) -> float | None:
    if snap.home is None or snap.position is None:
        return None
    return haversine_m(
        snap.home.lat_deg, snap.home.lon_deg, snap.position.lat_deg, snap.position.lon_deg
    )


def check_home(step: HomeStep, snap: Snapshot) -> Outcome:
    fails: list[str] = []
    has_home = snap.home is not None
    dist = home_distance_m(snap)
    exp: dict[str, Any] = {"set": step.set}
    exp_txt = ["home set" if step.set else "no home"]
    if step.set and not has_home:
        fails.append("no home position: wait for a GPS fix and for the vehicle to set home")
    if not step.set and has_home:
        fails.append("a home position is set")
    if step.max_distance_m is not None:
        exp["max_distance_m"] = step.max_distance_m
        exp_txt.append(f"≤ {_g(step.max_distance_m)} m from the vehicle")
        if dist is None and has_home:
            fails.append("no vehicle position to measure the distance to home")
        elif dist is not None and dist > step.max_distance_m:
            fails.append(
                f"home is {dist:.1f} m from the vehicle, allowed {_g(step.max_distance_m)} m"
            )
    measured = {"set": has_home, "distance_m": None if dist is None else round(dist, 2)}
    m_txt = (
        "no home"
        if not has_home
        else ("home set" + ("" if dist is None else f", {dist:.1f} m away"))
    )
    return outcome(fails, measured, exp, m_txt, ", ".join(exp_txt))


def check_battery(step: BatteryStep, snap: Snapshot) -> Outcome:
    fails: list[str] = []
    exp: dict[str, Any] = {}
    exp_txt: list[str] = []
    pct, volts = snap.battery_percent, snap.battery_voltage_v
    if step.min_percent is not None:
        exp["min_percent"] = step.min_percent
        exp_txt.append(f"≥ {_g(step.min_percent)} %")
        if pct is None:
            fails.append("battery charge not reported by the vehicle")
        elif pct < step.min_percent:
            fails.append(f"battery {pct:.0f} %, needs {_g(step.min_percent)} %")
    if step.min_voltage_v is not None:
        exp["min_voltage_v"] = step.min_voltage_v
        exp_txt.append(f"≥ {step.min_voltage_v:.2f} V")
        if volts is None:
            fails.append("battery voltage not reported by the vehicle")
        elif volts < step.min_voltage_v:
            fails.append(f"battery {volts:.2f} V, needs {step.min_voltage_v:.2f} V")
    measured = {
        "percent": None if pct is None else round(pct, 1),
        "voltage_v": None if volts is None else round(volts, 2),
    }
    m_txt = ", ".join(
        [
            "— %" if pct is None else f"{pct:.0f} %",
            "— V" if volts is None else f"{volts:.2f} V",
        ]
    )
    return outcome(fails, measured, exp, m_txt, ", ".join(exp_txt))


def check_link(step: LinkStep, snap: Snapshot) -> Outcome:
    fails: list[str] = []
    exp: dict[str, Any] = {}
    exp_txt: list[str] = []
    age, loss = snap.heartbeat_age_s, snap.link_loss_percent
    if step.max_heartbeat_age_s is not None:
        exp["max_heartbeat_age_s"] = step.max_heartbeat_age_s
        exp_txt.append(f"heartbeat ≤ {_g(step.max_heartbeat_age_s)} s old")
        if age is None:
            fails.append("no heartbeat heard")
        elif age > step.max_heartbeat_age_s:
            fails.append(
                f"last heartbeat {age:.1f} s ago, allowed {_g(step.max_heartbeat_age_s)} s"
            )
    if step.max_loss_percent is not None:
        exp["max_loss_percent"] = step.max_loss_percent
        exp_txt.append(f"loss ≤ {_g(step.max_loss_percent)} %")
        if loss is None:
            fails.append("no link-loss estimate yet")
        elif loss > step.max_loss_percent:
            fails.append(f"link loss {loss:.0f} %, allowed {_g(step.max_loss_percent)} %")
    if not snap.connected:
        fails.insert(0, "vehicle not connected")
    measured = {
        "connected": snap.connected,
        "heartbeat_age_s": None if age is None else round(age, 2),
        "loss_percent": loss,
    }
    m_txt = ", ".join(
        [
            "no heartbeat" if age is None else f"heartbeat {age:.1f} s ago",
            "loss —" if loss is None else f"loss {loss:.0f} %",
        ]
    )
    return outcome(fails, measured, exp, m_txt, ", ".join(exp_txt))


def check_mode(step: ModeStep, snap: Snapshot) -> Outcome:
    names = [m.value for m in step.expected]
    mode = snap.flight_mode
    fails = (
        [] if mode in step.expected else [f"mode is {mode.value}, expected {' or '.join(names)}"]
    )
    return outcome(
        fails,
        {"mode": mode.value},
        {"mode": names if len(names) > 1 else names[0]},
        mode.value,
        " or ".join(names),
    )


def check_armed(step: ArmedStep, snap: Snapshot) -> Outcome:
    word = {True: "armed", False: "disarmed"}
    fails = (
        []
        if snap.armed == step.expected
        else [f"vehicle is {word[snap.armed]}, expected {word[step.expected]}"]
    )
    return outcome(
        fails,
        {"armed": snap.armed},
        {"armed": step.expected},
        word[snap.armed],
        word[step.expected],
    )
