"""Pipelined parameter reads and writes over MAVSDK's mavlink_direct plugin.

MAVSDK's param plugin handles one parameter at a time and waits for each echo, so seven
parameters cost seven round trips (on a 100 ms radio link, well over a second). Here every
PARAM_SET / PARAM_REQUEST_READ goes out at once, the PARAM_VALUE answers are collected as they
arrive, and only the unanswered ones are sent again: a batch costs about one round trip.

PX4 packs INT32 values bytewise into the float field (px4-reference.md §3); mavlink_direct takes
fields as JSON, so an INT32 whose bit pattern is a NaN/inf float (negative values, for one)
cannot be expressed and goes through the typed param plugin instead. The same fallback serves
when mavlink_direct is unusable altogether.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import math
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage

from rtlctl.errors import RtlctlError
from rtlctl.params.catalogue import ParamType
from rtlctl.params.upload import WireValue, WriteResult
from rtlctl.vehicle.connection import Vehicle
from rtlctl.vehicle.params import ParamValue

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_AUTOPILOT_COMPONENT = 1
_INITIAL_RTO_S = 0.5  # until a round trip is measured; MAVSDK uses the same
_MIN_RTO_S = 0.03
_MAX_RTO_S = 1.5
READ_TRIES = 6  # then an unanswered name is checked against the full list (see read_current)


def encode_int32(value: int) -> float | None:
    """PX4's bytewise INT32 → float; None when that float is NaN/inf (not expressible in JSON)."""
    f = float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return f if math.isfinite(f) else None


def decode_int32(raw: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", raw))[0])


def to_float32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def decode_param_value(fields_json: str, bytewise: bool = True) -> WireValue | None:
    """A PARAM_VALUE's JSON → WireValue; None if it cannot be decoded exactly."""
    try:
        fields = json.loads(fields_json)
        name = str(fields["param_id"]).rstrip("\x00")
        mav_type = int(fields["param_type"])
        raw = float(fields["param_value"])
    except (ValueError, KeyError, TypeError):
        return None
    if mav_type == MAV_PARAM_TYPE_REAL32:
        return WireValue(name, ParamType.FLOAT, to_float32(raw))
    if mav_type == MAV_PARAM_TYPE_INT32:
        if bytewise:
            if not math.isfinite(raw):
                return None  # the bits did not survive JSON; read it with the typed call
            return WireValue(name, ParamType.INT32, decode_int32(raw))
        return WireValue(name, ParamType.INT32, int(raw))
    return None  # PX4 uses only INT32 and REAL32


@dataclass
class _Stats:
    """Round-trip estimate shared by every batch on this link (RFC 6298 smoothing)."""

    srtt_s: float | None = None
    rttvar_s: float = 0.0

    def sample(self, rtt_s: float) -> None:
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2
            return
        self.rttvar_s = 0.75 * self.rttvar_s + 0.25 * abs(self.srtt_s - rtt_s)
        self.srtt_s = 0.875 * self.srtt_s + 0.125 * rtt_s

    @property
    def rto_s(self) -> float:
        if self.srtt_s is None:
            return _INITIAL_RTO_S
        rto = 1.25 * self.srtt_s + 4 * self.rttvar_s + 0.01
        return min(_MAX_RTO_S, max(_MIN_RTO_S, rto))


_WRITE, _READ = 0, 1


@dataclass
class _Job:
    """One parameter's progress: PARAM_SET until echoed (stage _WRITE), then PARAM_REQUEST_READ
    until answered (stage _READ). A plain read starts at _READ."""

    name: str
    stage: int
    want: WireValue | None = None
    tries: int = 0
    first_sent: float = 0.0
    last_sent: float = 0.0
    next_due: float = 0.0
    echo: WireValue | None = None
    contrary_at: float | None = None
    result: WireValue | None = None
    done: bool = False


class BatchParams:
    """`ParamTransport` for rtlctl.params.upload on one connected vehicle. Use as a context
    manager (or call close()) so the PARAM_VALUE subscription is released before disconnect."""

    def __init__(self, vehicle: Vehicle, *, bytewise: bool = True,
                 use_direct: bool = True) -> None:
        self._vehicle = vehicle
        self._sysid = vehicle.sysid
        self._bytewise = bytewise
        self._loop = asyncio.get_running_loop()
        self._stats = _Stats()
        self._listener: Callable[[WireValue], None] | None = None
        self._inbox: collections.deque[WireValue] = collections.deque()
        self._wake_pending = False
        self._quiet_until = 0.0
        self._direct: MavlinkDirect | None = None
        self._handle: Any = None
        self.messages_sent = 0
        if use_direct:
            try:
                self._direct = MavlinkDirect(vehicle.system._system)
                self._handle = self._direct.subscribe_message("PARAM_VALUE", self._on_message)
            except Exception:  # an unusable plugin: fall back to the typed calls
                self._direct = None

    # -- lifecycle ----------------------------------------------------------------------
    def close(self) -> None:
        direct, self._direct = self._direct, None
        if direct is not None:
            with contextlib.suppress(Exception):
                direct.unsubscribe_message(self._handle)
            with contextlib.suppress(Exception):
                direct.destroy()

    def __enter__(self) -> BatchParams:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def pipelined(self) -> bool:
        return self._direct is not None

    # -- receiving (MAVSDK thread → loop) -----------------------------------------------
    def _on_message(self, message: MavlinkMessage, _user: Any) -> None:
        if message.system_id != self._sysid or message.component_id != _AUTOPILOT_COMPONENT:
            return
        value = decode_param_value(message.fields_json, self._bytewise)
        if value is None:
            return
        self._inbox.append(value)
        if not self._wake_pending:  # one loop wake-up for a burst of answers
            self._wake_pending = True
            with contextlib.suppress(RuntimeError):  # loop already closed
                self._loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        self._wake_pending = False
        while self._inbox:
            value = self._inbox.popleft()
            if self._listener is not None:
                self._listener(value)

    # -- sending ------------------------------------------------------------------------
    def _send(self, name: str, fields: dict[str, object]) -> bool:
        direct = self._direct
        if direct is None:
            return False
        body = {"target_system": self._sysid, "target_component": _AUTOPILOT_COMPONENT,
                "param_id": name, **fields}
        msg = MavlinkMessage(name_of(fields), 0, 0, self._sysid, _AUTOPILOT_COMPONENT,
                             json.dumps(body))
        try:
            # Queues the datagram and returns at once: no thread hop per message.
            direct.send_message(msg)
        except MavlinkDirectError:
            return False
        self.messages_sent += 1
        return True

    def _send_read(self, name: str) -> bool:
        return self._send(name, {"param_index": -1})

    def _send_write(self, want: WireValue) -> bool:
        if want.type is ParamType.INT32:
            raw = encode_int32(int(want.value)) if self._bytewise else float(int(want.value))
            if raw is None:
                return False
            return self._send(want.name, {"param_value": raw,
                                          "param_type": MAV_PARAM_TYPE_INT32})
        return self._send(want.name, {"param_value": to_float32(float(want.value)),
                                      "param_type": MAV_PARAM_TYPE_REAL32})

    async def _run(self, jobs: list[_Job], patience_s: float,
                   max_read_tries: int | None = None) -> list[str]:
        """Drive every job to an answer, resending the unanswered, until all are done or
        `patience_s` passes with no answer at all. Returns the names that could not be sent.

        A written parameter is read back with its own PARAM_REQUEST_READ as soon as its echo
        arrives, so the verification overlaps the other writes instead of waiting for them.
        An echo with another value (PX4 ignored the write) becomes final after one more round
        trip without a matching one, and is not resent. With `max_read_tries`, a read stops
        after that many sends if the link is evidently alive (a "canary" name, asked again
        with each resend, answered after the last send): PX4 never answers for a name it
        lacks. After any resend, answers to the duplicates are drained before the next batch,
        so a late reply can never pass for an answer to a later request.
        """
        wait = self._quiet_until - time.monotonic()
        if wait > 0:
            await asyncio.sleep(wait)
        by_name = {j.name: j for j in jobs}
        unsendable: list[str] = []
        wake = asyncio.Event()
        now = time.monotonic()
        last_progress = now
        last_alive = 0.0
        last_resend = 0.0
        canary: list[str] = []

        def send(job: _Job, t: float) -> bool:
            assert job.stage == _READ or job.want is not None
            ok = self._send_read(job.name) if job.stage == _READ else self._send_write(
                job.want)  # type: ignore[arg-type]
            if ok:
                job.tries += 1
                if job.tries == 1:
                    job.first_sent = t
                job.last_sent = t
                job.next_due = t + min(_MAX_RTO_S, self._stats.rto_s * (1.3 ** (job.tries - 1)))
            return ok

        def to_read(job: _Job, t: float) -> None:
            job.stage, job.tries = _READ, 0
            send(job, t)

        def listener(value: WireValue) -> None:
            nonlocal last_progress, last_alive
            t = time.monotonic()
            if canary and value.name == canary[0]:
                last_alive = t
            job = by_name.get(value.name)
            if job is None or job.done:
                return
            last_progress = last_alive = t
            if job.tries == 1:
                self._stats.sample(t - job.first_sent)
            if job.stage == _READ:
                job.result, job.done = value, True
                if max_read_tries is not None and not canary:
                    canary.append(job.name)
            elif job.want is not None and _same(value, job.want):
                job.echo, job.contrary_at = value, None
                to_read(job, t)
            else:
                job.echo = value
                if job.contrary_at is None:
                    job.contrary_at = t
            wake.set()

        self._listener = listener
        try:
            for job in jobs:
                if not send(job, now):
                    job.done = True
                    unsendable.append(job.name)
            while True:
                now = time.monotonic()
                open_jobs = [j for j in jobs if not j.done]
                if not open_jobs or now - last_progress >= patience_s:
                    break
                rto = self._stats.rto_s
                resent = False
                for job in open_jobs:
                    if job.stage == _WRITE and job.contrary_at is not None:
                        if now - job.contrary_at >= rto:
                            to_read(job, now)  # the vehicle kept another value: read it
                        continue
                    if job.next_due > now:
                        continue
                    if (job.stage == _READ and job.want is None and max_read_tries is not None
                            and job.tries >= max_read_tries and last_alive > job.last_sent):
                        job.done = True  # the vehicle answers others, not this one
                        continue
                    send(job, now)
                    resent = True
                if resent:
                    last_resend = now
                    if canary:
                        self._send_read(canary[0])
                open_jobs = [j for j in jobs if not j.done]
                if not open_jobs:
                    break
                deadline = min(
                    [j.contrary_at + rto if (j.stage == _WRITE and j.contrary_at is not None)
                     else j.next_due for j in open_jobs] + [last_progress + patience_s])
                wake.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(wake.wait(), timeout=max(0.0005, deadline - now))
        finally:
            self._listener = None
            if last_resend:
                self._quiet_until = last_resend + self._stats.rto_s
        return unsendable

    # -- ParamTransport -----------------------------------------------------------------
    async def read(self, names: Sequence[str], *, patience_s: float) -> dict[str, WireValue]:
        jobs = [_Job(n, _READ) for n in dict.fromkeys(names)]
        unsendable = await self._run(jobs, patience_s, max_read_tries=READ_TRIES)
        results = {j.name: j.result for j in jobs if j.result is not None}
        if unsendable:
            got = await asyncio.gather(*(self._typed_read(n) for n in unsendable))
            results.update({g.name: g for g in got if g is not None})
        return results

    async def write(self, values: Sequence[WireValue], *, patience_s: float) -> WriteResult:
        jobs = [_Job(v.name, _WRITE, want=v) for v in values]
        unsendable = await self._run(jobs, patience_s)
        echoes = {j.name: j.echo for j in jobs if j.echo is not None}
        readback = {j.name: j.result for j in jobs if j.result is not None}
        by_name = {v.name: v for v in values}
        for name in unsendable:  # e.g. a negative INT32: its bit pattern is a NaN float
            echo = await self._typed_write(by_name[name])
            if echo is not None:
                echoes[name] = echo
            got = await self._typed_read(name)
            if got is not None:
                readback[name] = got
        return WriteResult(echoes, readback)

    async def list_all(self) -> dict[str, WireValue]:
        """Every parameter the vehicle lists (PARAM_REQUEST_LIST through the typed plugin):
        the authoritative answer to "does it have X", used only when a read went unanswered."""
        everything = await self._vehicle.get_all_params()
        return {n: _wire(p) for n, p in everything.items()}

    # -- typed fallback -----------------------------------------------------------------
    async def _typed_read(self, name: str) -> WireValue | None:
        try:
            return _wire(await self._vehicle.get_param(name))
        except RtlctlError:
            return None

    async def _typed_write(self, value: WireValue) -> WireValue | None:
        try:
            await self._vehicle.set_param(value.name, value.value,
                                          "INT32" if value.type is ParamType.INT32 else "FLOAT")
        except RtlctlError:
            return await self._typed_read(value.name)
        return value  # MAVSDK checked the echo's value and type


def _same(got: WireValue, want: WireValue) -> bool:
    if got.type is not want.type:
        return False
    if want.type is ParamType.INT32:
        return int(got.value) == int(want.value)
    return math.isclose(float(got.value), to_float32(float(want.value)), rel_tol=1e-6,
                        abs_tol=1e-12)


def name_of(fields: dict[str, object]) -> str:
    return "PARAM_SET" if "param_value" in fields else "PARAM_REQUEST_READ"


def _wire(p: ParamValue) -> WireValue:
    return WireValue(p.name, ParamType(p.type), p.value)
