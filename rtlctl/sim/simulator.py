"""The running simulated vehicle: one thread, one selector loop, links + autopilot + streams.

One loop does everything (read packets, step physics in fixed simulated steps, send streams,
release delayed packets) and sleeps until the next thing is due, so the sim costs little CPU
at any speedup. The public API is `Simulator(cfg).start()/stop()/control(line)`.
"""

from __future__ import annotations

import math
import selectors
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from rtlctl.sim.commands import (
    Command,
    from_command_int,
    from_command_long,
    result_name,
)
from rtlctl.sim.config import DEFAULT_GCS_PORT, SimConfig
from rtlctl.sim.link import GcsLink
from rtlctl.sim.missions import MissionServer
from rtlctl.sim.offboard import Setpoint, SetpointKind, wants_position, wants_velocity, yaw_of
from rtlctl.sim.onboard import onboard_builders, resolve_stream, stream_rates
from rtlctl.sim.params import SetOutcome
from rtlctl.sim.personalities import personality_for
from rtlctl.sim.signing import SimSigning
from rtlctl.sim.standard_modes import available_modes
from rtlctl.sim.telemetry import StreamSchedule

M = mavlink
WALL_TICK_S = 0.02  # physics runs at least this often in wall time
# streams wake the loop at most this often; a faster stream (ATTITUDE 100 Hz) is sent several
# to a pass, each with its own timestamp, batched in one datagram (cheap on two cores)
STREAM_GAP_S = 0.02
LOOP_REPEAT_S = 0.05  # one ask heard through both routes of a loop arrives within this
_print_lock = threading.Lock()


def _print_line(line: str) -> None:
    with _print_lock:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


class Simulator:
    def __init__(self, cfg: SimConfig) -> None:
        cfg.validate()
        self.cfg = cfg
        self._out: Callable[[str], None] = cfg.log or _print_line
        self.persona = personality_for(cfg)
        self.params = self.persona.make_params(cfg)
        self.ap = self.persona.make_autopilot(cfg, self.params, self.log, self._statustext)
        self.builder = self.persona.make_builder(self.ap, self.params)
        self.crashed: str | None = None  # why the emulated autopilot died (it stops answering)
        self._heartbeat_mode_changes = 0
        self.links: list[GcsLink] = []
        self.signing = SimSigning(cfg.signing_key, self.log)
        self._asked_at: dict[tuple[Any, int], float] = {}  # (destination, msg id) → wall time
        self._twins: list[list[int]] = []
        self.schedules: list[StreamSchedule] = []
        self._pending_texts: list[Any] = []
        self._current: int | None = None  # index of the link whose message is being handled
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall0 = time.monotonic()
        self._sim_debt = 0.0
        self._last_phys = self._wall0
        self._link_cut = False
        # `pause` (a control line): simulated time stands still — no motion, no phase timer, no
        # land detector — while the links, commands and telemetry go on, so a test can start a
        # process and wait for it to attach without racing a return at speedup 20
        self.paused = False
        # hold-next-param: the PARAM_SET to start holding at ("" any), then what is held
        self._hold_at: str | None = None
        self._held: list[tuple[int, Any]] | None = None
        self.phys_dt = 0.02 if cfg.speedup <= 25 else 0.05
        self.commands = self.persona.make_commands(
            self.ap,
            send_message=self._send_requested,
            set_interval=self._set_interval,
            send_modes=self._send_available_modes,
        )
        self.stream = resolve_stream(cfg.stream, cfg.gcs_ports, DEFAULT_GCS_PORT)
        self.stream_rates = stream_rates(self.stream)
        if self.stream_rates is not None:
            self.builder.add_builders(onboard_builders(self.builder))
        self._last_streams = 0.0  # wall time of the last stream pass
        self.missions = MissionServer(
            self.ap.missions, sysid=cfg.sysid, reply=self._reply, log=self.log,
            say=self._statustext, ack_stray_requests=self.persona.ack_stray_mission_requests,
        )

    # -- lifecycle -------------------------------------------------------------------------
    @property
    def connect_url(self) -> str:
        return f"udpin://127.0.0.1:{self.cfg.gcs_ports[0]}"

    def startup_line(self) -> str:
        dests = ", ".join(f"127.0.0.1:{p}" for p in self.cfg.gcs_ports)
        return (
            f"rtlctl sim: {self.persona.label} {self.cfg.vehicle} sysid {self.cfg.sysid} "
            f"sending to {dests} -- connect with --connect {self.connect_url}"
        )

    def start(self) -> Simulator:
        if self._thread is not None:
            return self
        self.open()
        self._thread = threading.Thread(target=self._run, name="rtlctl-sim", daemon=True)
        self.log(self.startup_line())
        self.log(f"mode {self.ap.mode_name}")
        if self.signing.active:
            self.log("signing on: messages not signed with the key are ignored")
        self._thread.start()
        return self

    def open(self) -> None:
        """Open the links and start the clocks, without a thread (a fleet runs many in one)."""
        cfg = self.cfg
        now = time.monotonic()
        self._wall0 = self._last_phys = now
        for i, port in enumerate(cfg.gcs_ports):
            link = GcsLink(
                port, sysid=cfg.sysid, loss=cfg.loss, latency_s=cfg.latency_ms / 1000.0,
                seed=cfg.seed, index=i, signing=self.signing,
            )
            self.links.append(link)
            sched = self.persona.make_schedule(now)
            if self.stream_rates is not None:
                sched.use_rates(self.stream_rates, now)
            if cfg.heartbeat_hz != 1.0:
                sched.rates[M.MAVLINK_MSG_ID_HEARTBEAT] = cfg.heartbeat_hz
            self.schedules.append(sched)
        # each link, and the others to the same port (a routing loop: answers go both ways)
        self._twins = [[j for j, other in enumerate(self.links) if other.dest == link.dest]
                       for link in self.links]
        self.ap.wall = 0.0
        self._heartbeat_mode_changes = self.ap.mode_changes

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        self.close()

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links.clear()

    def __enter__(self) -> Simulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def log(self, line: str) -> None:
        self._out(line)

    def wall_elapsed(self) -> float:
        return time.monotonic() - self._wall0

    # -- control channel -------------------------------------------------------------------
    def control(self, line: str) -> str:
        from rtlctl.sim.control import run_control

        with self._lock:
            self._sync_clock(time.monotonic())
            return run_control(self, line)

    def cut_link(self, seconds: float) -> None:
        until = time.monotonic() + max(0.0, seconds)
        for link in self.links:
            link.cut(until)
        if not self._link_cut:
            self._link_cut = True
            self.log("link cut")

    # -- the loop --------------------------------------------------------------------------
    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        self.register(sel)
        try:
            while not self._stop.is_set():
                timeout = self.next_wakeup() - time.monotonic()
                if self.crashed is not None:
                    timeout = 0.2  # dead: only drain the sockets
                events = sel.select(max(0.0, min(timeout, 0.05)))
                self.service([int(key.data[1]) for key, _mask in events])
        except Exception as exc:  # keep one line, never a silent dead vehicle
            self.log(f"error: simulator loop crashed: {exc!r}")
            raise
        finally:
            sel.close()

    def register(self, sel: selectors.BaseSelector) -> None:
        """Put this vehicle's sockets on `sel`; each key's data is (simulator, link index)."""
        for i, link in enumerate(self.links):
            sel.register(link.sock, selectors.EVENT_READ, (self, i))

    def service(self, readable: list[int]) -> None:
        """One pass of the loop: read the readable links, step physics, send what is due."""
        with self._lock:
            now = time.monotonic()
            self._sync_clock(now)
            if self.crashed is not None:
                for idx in readable:
                    self.links[idx].read_socket()  # dead: drain, answer nothing
                return
            for idx in readable:
                for msg in self.links[idx].read_socket():
                    self._handle(idx, msg)
            for idx, link in enumerate(self.links):
                for msg in link.due_incoming():
                    self._handle(idx, msg)
            self._physics(now)
            self.missions.tick(now)
            self._check_link(now)
            self._send_streams(now)
            self._flush_texts()
            for link in self.links:
                link.flush_outgoing()

    def crash(self, reason: str) -> None:
        """Die as ArduPilot's SITL did: from now on nothing is answered or sent."""
        if self.crashed is None:
            self.crashed = reason
            self.log(f"crashed: {reason}; the autopilot stops answering (as its SITL did)")

    def _sync_clock(self, now: float) -> None:
        self.ap.wall = now - self._wall0
        self.missions.now = now
        for link in self.links:
            link.now = now

    def next_wakeup(self) -> float:
        t = self._last_phys + WALL_TICK_S
        for sched in self.schedules:
            t = min(t, max(sched.next_time(), self._last_streams + STREAM_GAP_S))
        for link in self.links:
            due = link.next_due()
            if due is not None:
                t = min(t, due)
        return t

    def _physics(self, now: float) -> None:
        elapsed = now - self._last_phys
        if elapsed < WALL_TICK_S * 0.5:
            return
        self._last_phys = now
        if self.paused:
            return
        self._sim_debt += min(elapsed, 0.5) * self.cfg.speedup
        steps = 0
        while self._sim_debt >= self.phys_dt and steps < 5000:
            self.ap.step(self.phys_dt)
            self._sim_debt -= self.phys_dt
            steps += 1

    def step_sim(self, seconds: float) -> None:
        """Advance simulated time by `seconds` without waiting (in-process tests)."""
        with self._lock:
            self._sync_clock(time.monotonic())
            n = int(seconds / self.phys_dt + 0.5)
            for _ in range(n):
                self.ap.step(self.phys_dt)

    def _check_link(self, now: float) -> None:
        if self._link_cut and all(now >= link.cut_until for link in self.links):
            self._link_cut = False
            self.log("link restored")

    # -- sending ---------------------------------------------------------------------------
    def _send_streams(self, now: float) -> None:
        self.builder.new_tick()
        self._last_streams = now
        if self.persona.heartbeat_on_mode_change and (
            self.ap.mode_changes != self._heartbeat_mode_changes
        ):
            self._heartbeat_mode_changes = self.ap.mode_changes
            for link in self.links:  # the new mode is visible at once, not at the next second
                link.send(self.builder.build(M.MAVLINK_MSG_ID_HEARTBEAT))
        if self.ap.rc_moved_wall is not None:
            for sched in self.schedules:
                sched.enable(M.MAVLINK_MSG_ID_RC_CHANNELS, 5.0, now)
        for link, sched in zip(self.links, self.schedules, strict=True):
            link.begin_batch()  # one datagram per tick, as PX4's UDP transport does
            for msg_id, count in sched.due(now):
                for i in range(count):
                    if i:
                        self.builder.forget(msg_id)  # another one: its own timestamp
                    msg = self.builder.build(msg_id)
                    if msg is not None:
                        link.send(msg)
            link.end_batch()

    def _statustext(self, text: str, severity: int) -> None:
        self.log(f"statustext {text}")
        self._pending_texts.extend(self.builder.statustext(text, severity))

    def _flush_texts(self) -> None:
        texts, self._pending_texts = self._pending_texts, []
        for msg in texts:
            for link in self.links:
                link.send(msg)

    def _reply(self, idx: int, msg: Any) -> None:
        self.links[idx].send(msg)

    def _send_requested(self, msg_id: int) -> bool:
        idx = self._current
        if idx is None or not self.builder.known(msg_id):
            return False
        # Two links to one port are a routing loop: the ask comes in through both routes, and a
        # real autopilot answers it once (PX4 sends only fresh data), the loop copying the
        # answer. Answering each copy afresh would hide the loop behind two rising clocks.
        twins = self._twins[idx]
        if len(twins) > 1:
            now = time.monotonic()
            key = (self.links[idx].dest, msg_id)
            last = self._asked_at.get(key)
            self._asked_at[key] = now
            if last is not None and now - last < LOOP_REPEAT_S:
                return True
        self.builder.new_tick()
        msg = self.builder.build(msg_id)
        if msg is None:
            return False
        for i in twins:
            self._reply(i, msg)
        return True

    def _send_available_modes(self, mode_index: int) -> bool:
        idx = self._current
        msgs = available_modes(self.cfg, mode_index) if idx is not None else None
        if idx is None or msgs is None:
            return False
        for msg in msgs:
            self._reply(idx, msg)
        return True

    def _set_interval(self, msg_id: int, interval_us: float) -> bool:
        idx = self._current
        if idx is None:
            return False
        return self.schedules[idx].set_interval(msg_id, interval_us, time.monotonic())

    # -- receiving -------------------------------------------------------------------------
    def _for_us(self, msg: Any) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, self.cfg.sysid)

    # -- hold-next-param: a write whose echo waits until told (a Ctrl-C between two writes)
    def hold_next_param(self, name: str | None) -> None:
        self._hold_at = name or ""

    def release_params(self) -> int:
        """Handle, in their order, the parameter messages held since the hold began."""
        held, self._held, self._hold_at = self._held or [], None, None
        for idx, msg in held:
            self._handle(idx, msg)
        if held:
            self.log(f"param_hold released {len(held)} message(s)")
        return len(held)

    def _holds(self, idx: int, msg: Any, kind: str) -> bool:
        if not kind.startswith("PARAM_"):
            return False
        if self._held is None and kind == "PARAM_SET" and self._hold_at in ("", str(msg.param_id)):
            self._held = []
            self.log(f"param_hold {msg.param_id}: held until release-params")
        if self._held is None:
            return False
        if kind == "PARAM_SET" and self._held:
            self.log(f"param_hold queued {msg.param_id}")
        self._held.append((idx, msg))
        return True

    def _handle(self, idx: int, msg: Any) -> None:
        kind = msg.get_type()
        if not self._for_us(msg):
            return  # MAVSDK with udpin sends to every endpoint it heard: filter on target
        if self._hold_at is not None and self._holds(idx, msg, kind):
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_component not in (0, 1):
                return
            cmd = from_command_long(msg) if kind == "COMMAND_LONG" else from_command_int(msg)
            self._command(idx, msg, cmd)
        elif kind == "PARAM_REQUEST_LIST":
            self.log(f"param_request_list from {msg.get_srcSystem()}/{msg.get_srcComponent()}")
            for name in self.params.names:
                self._reply(idx, self.builder.param_value(name))
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(idx, msg)
        elif kind == "PARAM_SET":
            self._param_set(msg)
        elif kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self._setpoint(kind, msg)
        elif kind == "REQUEST_DATA_STREAM":
            self.schedules[idx].request_data_stream(
                int(msg.req_stream_id), float(msg.req_message_rate), bool(msg.start_stop),
                time.monotonic(),
            )
        elif kind == "SET_MODE":
            self.commands.set_mode_message(int(msg.base_mode), int(msg.custom_mode))
        elif kind.startswith("MISSION_"):
            self.missions.handle(idx, msg)
        elif kind == "SETUP_SIGNING":
            self._setup_signing(msg)

    def _setup_signing(self, msg: Any) -> None:
        """As ArduPilot: no reply; the all-zero key turns signing off. The key is not logged."""
        key = bytes(msg.secret_key)
        self.signing.set_key(key, int(msg.initial_timestamp))
        self.log("signing set up" if self.signing.active else "signing disabled")

    def _command(self, idx: int, msg: Any, cmd: Command) -> None:
        self._current = idx
        try:
            result = self.commands.handle(cmd)
        finally:
            self._current = None
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        ack = M.MAVLink_command_ack_message(cmd.command, result, 0, 0, src_sys, src_comp)
        self._reply(idx, ack)
        self.log(f"cmd {cmd.name} from {src_sys}/{src_comp} -> {result_name(result)}")

    def _param_read(self, idx: int, msg: Any) -> None:
        name: str | None
        if msg.param_index >= 0:
            name = self.params.name_at(int(msg.param_index))
        else:
            name = str(msg.param_id)
        if name is not None and name in self.params:
            self._reply(idx, self.builder.param_value(name))

    def _param_set(self, msg: Any) -> None:
        name = str(msg.param_id)
        raw = float(msg.param_value)
        outcome, value = self.params.set_from_mavlink(name, raw, msg.param_type)
        if outcome is SetOutcome.UNKNOWN:
            self.log(f"param_set {name} ? -> ignored (unknown)")
            return
        if outcome is SetOutcome.DROPPED:
            self.log(f"param_set {name} {raw!r} -> ignored (not a number)")
            return
        if outcome is SetOutcome.CRASHED:
            self.log(f"param_set {name} {raw:.0f} -> crashed")
            self.crash(getattr(self.params, "crash_reason", None) or f"PARAM_SET {name}")
            return
        shown = self.params.shown(name, raw, msg.param_type)
        if outcome is SetOutcome.LIED:
            self.log(f"param_set {name} {shown} -> lied (kept {self.params.format(name)})")
        else:
            self.log(f"param_set {name} {shown} -> {outcome.value}")
        if self.params.save_error is not None:
            self.log(f"error: {self.params.save_error}")
        param_msg = self.builder.param_value(name, value if outcome is SetOutcome.LIED else None)
        for link in self.links:
            link.send(param_msg)

    def _setpoint(self, kind: str, msg: Any) -> None:
        ap = self.ap
        mask = int(msg.type_mask)
        yaw = yaw_of(msg)
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            frame = int(msg.coordinate_frame)
            vn, ve, vd = float(msg.vx), float(msg.vy), float(msg.vz)
            if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD):
                c, s = math.cos(ap.model.state.yaw), math.sin(ap.model.state.yaw)
                vn, ve = c * vn - s * ve, s * vn + c * ve
            if wants_position(mask):
                x, y, z = float(msg.x), float(msg.y), float(msg.z)
                if frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED):
                    st = ap.model.state
                    x, y, z = st.n + x, st.e + y, -st.up + z
                sp = Setpoint(SetpointKind.POSITION, x, y, -z, yaw_rad=yaw)
            elif wants_velocity(mask):
                sp = Setpoint(SetpointKind.VELOCITY, vn=vn, ve=ve, vu=-vd, yaw_rad=yaw)
            else:
                return
        else:
            frame = int(msg.coordinate_frame)
            if wants_position(mask):
                lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
                if frame in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL):
                    up = float(msg.alt) - ap.alt0
                else:  # PX4: relative to the estimator origin; ArduPilot: to home
                    up = ap.relative_alt_up(float(msg.alt))
                n, e, _ = ap.to_local(lat, lon, ap.alt0)
                sp = Setpoint(SetpointKind.POSITION, n, e, up, yaw_rad=yaw)
            elif wants_velocity(mask):
                sp = Setpoint(
                    SetpointKind.VELOCITY, vn=float(msg.vx), ve=float(msg.vy), vu=-float(msg.vz),
                    yaw_rad=yaw,
                )
            else:
                return
        ap.offboard.record(ap.wall, sp)

    # -- reports ---------------------------------------------------------------------------
    def stats(self) -> dict[str, object]:
        sent: dict[str, int] = {}
        received: dict[str, int] = {}
        per_link = []
        for link in self.links:
            for k, v in link.sent.items():
                sent[k] = sent.get(k, 0) + v
            for k, v in link.received.items():
                received[k] = received.get(k, 0) + v
            per_link.append(
                {
                    "gcs_port": link.gcs_port,
                    "sent": dict(link.sent),
                    "received": dict(link.received),
                    "dropped_out": link.dropped_out,
                    "dropped_in": link.dropped_in,
                }
            )
        off = self.ap.offboard.stats()
        last = off.get("last_rx_wall_s")
        off["last_setpoint_age_s"] = (
            round(self.ap.wall - float(last), 3) if isinstance(last, float) else None
        )
        return {
            "wall_s": round(self.ap.wall, 3),
            "sim_time_s": round(self.ap.sim_time, 3),
            "sent": sent,
            "received": received,
            "links": per_link,
            "offboard": off,
            "signing": {"on": self.signing.active, "rejected": dict(self.signing.rejected)},
        }
