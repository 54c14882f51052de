"""`rtlctl sim` held to the real autopilots, on the same kind of link, each difference beyond a
stated tolerance a failure: message types and rates at rest, HEARTBEAT rate at a speed factor,
the RTL parameters' names and types, the mission protocol's answers (rally frames reported
after an upload, counts, errors), the mode numbers on Return.

The PX4 twin is `rtlctl sim --px4-version 1.18` (PX4 main behaves as the 1.18 release will):
`--stream onboard` on the API link (PX4's 14540, mode onboard) and `--stream normal` on a
ground-station link (14550, mode normal), `--heartbeat-hz N` for PX4 at speed factor N; the
ArduCopter twin `--autopilot ardupilot`.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from tests.conftest import SimProcess, sim_args
from tests.mission_raw_gcs import RawGcs, rally_item
from tests.ports import free_udp_port
from tests.sitl.autopilots import Autopilot
from tests.sitl.conftest import Autopilots
from tests.sitl.gcs import Gcs, offset

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(400)]

RATE_WINDOW_S = 8.0
RATE_TOLERANCE = 0.25  # relative, per message type (and at least 1 message/s)
MIN_RATE_HZ = 1.5  # message types below this at rest are compared by presence only
PX4_RETURN = (4 << 16) | (5 << 24)
RALLY = 2  # MAV_MISSION_TYPE_RALLY
# A named difference: ArduCopter probes every link with TIMESYNC unasked; the sim leaves it
# out (rtlctl and MAVSDK ignore it, and it carries no state)
NAMED_AP_DIFFERENCES = {"TIMESYNC"}


@pytest.fixture
def sims() -> Iterator[list[SimProcess]]:
    started: list[SimProcess] = []
    yield started
    for s in reversed(started):
        s.stop()


def sim_for(sims: list[SimProcess], *args: str, speedup: float = 1,
            start: tuple[float, float, float] | None = None, autopilot: str = "px4") -> SimProcess:
    kw: dict[str, Any] = {"speedup": speedup, "autopilot": autopilot, "extra_args": list(args)}
    if autopilot == "px4":
        kw["px4_version"] = os.environ.get("RTLCTL_SITL_TWIN_PX4", "1.18")
    if start is not None:
        kw["start"] = start
    ports = [free_udp_port()]
    sim = SimProcess(sim_args(gcs_ports=ports, **kw), ports)
    sims.append(sim)  # stopped by the fixture even when it never starts
    sim.wait_started(60)  # beside real autopilots on a loaded machine
    return sim


def _once_past(deadline: float) -> Callable[[object], bool]:
    """A wait_msg predicate: any message once `deadline` (time.monotonic) has passed."""
    return lambda _m: time.monotonic() > deadline


def stream_args(stream: str) -> list[str]:
    """--stream onboard|normal; RTLCTL_SITL_TWIN_STREAM=0 leaves it out (a sim before it)."""
    return [] if os.environ.get("RTLCTL_SITL_TWIN_STREAM") == "0" else ["--stream", stream]


def rates(gcs: Gcs, window_s: float = RATE_WINDOW_S,
          clock: str = "wall") -> dict[str, float]:
    """Messages per second from the vehicle (its system id) over `window_s` of wall time, per
    second of the wall or (clock="vehicle") of the vehicle's own time_boot_ms: PX4 SITL in
    lockstep schedules its streams in simulated time, which falls behind the wall when the
    machine is loaded (31 ATTITUDE a wall second instead of 50, measured beside a busy run)."""
    before = Counter(gcs.counts)
    t0, boot0_ms = time.monotonic(), gcs.boot_ms
    gcs.wait_fix("streaming", lambda f: f.t_s > t0 + window_s, window_s + 20)
    dt = time.monotonic() - t0 if clock == "wall" else (gcs.boot_ms - boot0_ms) / 1000.0
    assert dt > 0, f"the vehicle's clock did not move ({clock})"
    after = Counter(gcs.counts)
    return {kind: (n - before[(src, kind)]) / dt
            for (src, kind), n in after.items() if src == gcs.sysid and n > before[(src, kind)]}


def compare_rates(real: dict[str, float], sim: dict[str, float]) -> list[str]:
    problems = []
    for kind, hz in sorted(real.items()):
        if kind.startswith("UNKNOWN"):
            continue
        got = sim.get(kind, 0.0)
        if hz >= MIN_RATE_HZ:
            if abs(got - hz) > max(1.0, RATE_TOLERANCE * hz):
                problems.append(f"{kind}: real {hz:.1f}/s, sim {got:.1f}/s")
        elif got == 0.0 and hz * RATE_WINDOW_S >= 2:
            # Seen at least twice in the window: "never" in the sim is a missing message. Once
            # is the phase of a slow stream (PX4's PING at 0.1 Hz in an 8 s window: 0 or 1).
            problems.append(f"{kind}: real {hz:.2f}/s, sim never")
    for kind, hz in sorted(sim.items()):
        if hz >= MIN_RATE_HZ and kind not in real:
            problems.append(f"{kind}: sim {hz:.1f}/s, real never")
    total_real, total_sim = sum(real.values()), sum(sim.values())
    if abs(total_sim - total_real) > RATE_TOLERANCE * total_real:
        problems.append(f"total: real {total_real:.0f}/s, sim {total_sim:.0f}/s")
    return problems


@pytest.mark.parametrize(("link", "stream"), [("api", "onboard"), ("gcs", "normal")])
def test_px4_message_rates_at_rest_match(autopilots: Autopilots, sims: list[SimProcess],
                                         link: str, stream: str) -> None:
    ap = autopilots.px4("quadx")
    port = ap.api_port if link == "api" else ap.gcs_port
    real_gcs = Gcs(port, ap.sysid)
    autopilots.gcss.append(real_gcs)
    real = rates(real_gcs, clock="vehicle")
    sim = sim_for(sims, *stream_args(stream))
    sim_gcs = Gcs(sim.gcs_port, 1)
    autopilots.gcss.append(sim_gcs)
    problems = compare_rates(real, rates(sim_gcs, clock="vehicle"))
    assert not problems, "sim vs PX4 main on the " + link + " link:\n" + "\n".join(problems)


def test_arducopter_sends_only_heartbeat_until_asked(autopilots: Autopilots,
                                                     sims: list[SimProcess]) -> None:
    ap = autopilots.arducopter()
    sim = sim_for(sims, autopilot="ardupilot")
    seen = {}
    for name, port, sysid in (("real", ap.gcs_port, ap.sysid), ("sim", sim.gcs_port, 1)):
        g = Gcs(port, sysid, ask_streams=False)
        autopilots.gcss.append(g)
        t0 = time.monotonic()
        g.wait_msg("HEARTBEAT", 20, _once_past(t0 + 4))
        seen[name] = {k for (src, k) in g.counts if src == sysid} - NAMED_AP_DIFFERENCES
    assert seen["sim"] == seen["real"], seen


def test_px4_heartbeat_rate_at_a_speed_factor(autopilots: Autopilots,
                                             sims: list[SimProcess]) -> None:
    """PX4 SITL at speed factor N sends N HEARTBEATs a wall second while it keeps up (lockstep:
    its 1 Hz is simulated time; measured in its own clock, times N, so that a loaded machine,
    where it falls behind, does not change the figure). The sim reproduces it with
    --heartbeat-hz N, within 25 %. A named choice: --speedup alone (the sim's physics, not
    PX4's lockstep) keeps the 1 Hz of a real vehicle."""
    ap = autopilots.px4("quadx", speed=3)
    real_gcs = Gcs(ap.api_port, ap.sysid)
    autopilots.gcss.append(real_gcs)
    real = rates(real_gcs, clock="vehicle")["HEARTBEAT"] * 3
    assert abs(real - 3) <= 0.75, real
    twin = sim_for(sims, *stream_args("onboard"), "--heartbeat-hz", "3", speedup=3)
    plain = sim_for(sims, speedup=3)
    got = {}
    for name, sim in (("twin", twin), ("plain", plain)):
        g = Gcs(sim.gcs_port, 1)
        autopilots.gcss.append(g)
        got[name] = rates(g).get("HEARTBEAT", 0.0)
    assert abs(got["twin"] - real) <= 0.25 * real, f"real {real:.2f}/s, sim {got}"
    assert abs(got["plain"] - 1.0) <= 0.25, got


def param_types(gcs: Gcs, prefixes: tuple[str, ...], timeout_s: float = 180) -> dict[str, int]:
    """PARAM_REQUEST_LIST: every parameter starting with one of `prefixes`, with its type."""
    out: dict[str, int] = {}
    total: int | None = None
    seen: set[int] = set()
    deadline = time.monotonic() + timeout_s
    gcs.m.mav.param_request_list_send(gcs.sysid, 1)
    while time.monotonic() < deadline and (total is None or len(seen) < total):
        msg = gcs._take("PARAM_VALUE", lambda _p: True, 2.0)
        if msg is None:
            if total is not None:  # fill the gaps one by one
                for i in sorted(set(range(total)) - seen)[:50]:  # loaded machine: gaps
                    gcs.m.mav.param_request_read_send(gcs.sysid, 1, b"", i)
            else:
                gcs.m.mav.param_request_list_send(gcs.sysid, 1)
            continue
        total = int(msg.param_count)
        if msg.param_index < 65535:
            seen.add(int(msg.param_index))
        if msg.param_id.startswith(prefixes):
            out[msg.param_id] = int(msg.param_type)
    assert total is not None and len(seen) >= total, f"parameters incomplete: {len(seen)}/{total}"
    return out


@pytest.mark.parametrize("kind", ["px4", "arducopter"])
def test_rtl_parameter_names_and_types_match(autopilots: Autopilots, sims: list[SimProcess],
                                             kind: str) -> None:
    if kind == "px4":
        ap = autopilots.px4("quadx")
        sim = sim_for(sims)
    else:
        ap = autopilots.arducopter()
        sim = sim_for(sims, autopilot="ardupilot")
    real_gcs = autopilots.gcs(ap)
    sim_gcs = Gcs(sim.gcs_port, 1)
    autopilots.gcss.append(sim_gcs)
    real = param_types(real_gcs, ("RTL_",))
    got = param_types(sim_gcs, ("RTL_",))
    assert got == real, {"only real": sorted(set(real) - set(got)),
                         "only sim": sorted(set(got) - set(real)),
                         "types differ": sorted(n for n in set(real) & set(got)
                                                if real[n] != got[n])}


def mission_answers(port: int, home: tuple[float, float]) -> dict[str, Any]:
    """The mission protocol as a plain GCS sees it: upload two frame-3 rally points, download
    (frames, count), ask for an item past the end (the error), clear, download again."""
    a = offset(home[0], home[1], 50, 0)
    b = offset(home[0], home[1], -30, 40)
    with RawGcs(port) as raw:
        ack = raw.upload([rally_item(*a, 20.0, 3), rally_item(*b, 25.0, 3)], RALLY)
        items = raw.download(RALLY)
        raw.drain()
        from pymavlink.dialects.v20 import common as m
        raw.send(m.MAVLink_mission_request_int_message(raw.target, 1, 5, RALLY))
        err = raw.recv(["MISSION_ACK", "MISSION_ITEM_INT"], 3.0)
        cleared = raw.clear(RALLY)
        after = raw.download(RALLY)
    return {"upload_ack": ack, "frames": [i.frame for i in items], "count": len(items),
            "z": [round(i.z, 3) for i in items],
            "past_end": None if err is None else (err.get_type(), getattr(err, "type", None)),
            "clear_ack": cleared, "count_after_clear": len(after)}


@pytest.mark.parametrize("kind", ["px4", "arducopter"])
def test_mission_protocol_answers_match(autopilots: Autopilots, sims: list[SimProcess],
                                        kind: str) -> None:
    ap: Autopilot
    if kind == "px4":
        ap, sim = autopilots.px4("quadx"), sim_for(sims)
    else:
        ap, sim = autopilots.arducopter(), sim_for(sims, autopilot="ardupilot")
    home = (47.397742, 8.545594)
    real = mission_answers(ap.gcs_port, home)
    got = mission_answers(sim.gcs_port, home)
    assert got == real, {"real": real, "sim": got}


def test_px4_mode_numbers_on_return_match(autopilots: Autopilots,
                                          sims: list[SimProcess]) -> None:
    """NAV_RETURN_TO_LAUNCH from a hover: the HEARTBEAT's base_mode and custom_mode."""
    from tests.sitl.flying import px4_fly_out

    ap = autopilots.px4("quadx")
    real_gcs = autopilots.gcs(ap)
    px4_fly_out(real_gcs, 30, 0, 10)
    sim = sim_for(sims, start=(30, 0, 10))
    sim_gcs = Gcs(sim.gcs_port, 1)
    autopilots.gcss.append(sim_gcs)
    seen = {}
    for name, g in (("real", real_gcs), ("sim", sim_gcs)):
        assert g.command(20) == 0
        hb = g.wait_msg("HEARTBEAT", 15, lambda h: h.custom_mode == PX4_RETURN)
        seen[name] = (hb.base_mode, hb.custom_mode, hb.type, hb.autopilot)
    assert seen["sim"] == seen["real"], seen


def test_arducopter_mode_number_on_rtl_matches(autopilots: Autopilots,
                                               sims: list[SimProcess]) -> None:
    from tests.sitl.flying import arducopter_fly_out

    ap = autopilots.arducopter()
    real_gcs = autopilots.gcs(ap)
    arducopter_fly_out(real_gcs, 20, 0, 8)
    sim = sim_for(sims, autopilot="ardupilot", start=(20, 0, 8))
    sim_gcs = Gcs(sim.gcs_port, 1)
    autopilots.gcss.append(sim_gcs)
    seen = {}
    for name, g in (("real", real_gcs), ("sim", sim_gcs)):
        assert g.command(176, 1, 6) == 0
        hb = g.wait_msg("HEARTBEAT", 15, lambda h: h.custom_mode == 6)
        seen[name] = (hb.base_mode & 0x80, hb.custom_mode, hb.type, hb.autopilot)
    assert seen["sim"] == seen["real"], seen
