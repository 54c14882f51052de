"""Pipelined parameter reads and writes: the bookkeeping that makes one burst a verified batch.

MAVSDK's param plugin handles one parameter at a time and waits for each echo, so seven
parameters cost seven round trips (on a 100 ms radio link, well over a second). Here every
parameter's PARAM_SET goes out with its PARAM_REQUEST_READ right behind it, all in one burst,
the PARAM_VALUE answers are collected as they arrive, and only what is still open is sent again:
a verified batch costs one round trip.

Why one burst is still a verified write: a vehicle handles one link's messages in order and
answers in order, so the read's answer is generated after the set was applied. The catch is
that the echo and the read's answer are both PARAM_VALUE for the same name; `judge_write` tells
them apart by counting (each PARAM_SET yields at most one echo, each read at most one answer, and
the answers keep the order of the requests), and `Ledger` keeps answers to earlier requests —
late duplicates of an earlier batch — from being counted at all.

The judging (`judge_write` and its helpers), the round-trip estimator (`RttEstimator`) and the
`Ledger` are pure. `BatchParams` drives them over `rtlctl.vehicle.param_batch.ParamMessages`
(the raw messages; no MAVSDK here) and encodes values with the autopilot's encoding
(rtlctl.base.paramcodec: PX4 packs INT32 bytewise into the float field, px4-reference.md §3).
A value
the raw messages cannot carry (an INT32 whose bit pattern is a NaN/inf float, as negative ones
are), and every value when mavlink_direct is unusable, goes through the typed param plugin.

ArduPilot C-casts every integer (INT8/INT16/INT32) into the float (paramcodec.C_CAST): a
PX4-style bytewise 2000 would set RTL_ALT to 0 there, so the encoding is the vehicle's, never a
guess; its narrower integers arrive with their own MAV_PARAM_TYPE and keep their width
(`WireValue.int_bits`), and an integer a float32 cannot hold exactly is never sent.
"""

from __future__ import annotations

import asyncio
import collections
import math
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum

from rtlctl.base.errors import RtlctlError
from rtlctl.base.paramcodec import PX4_BYTEWISE, Bytewise, ParamEncoding, ParamType, to_float32
from rtlctl.params.upload import WireValue, WriteResult
from rtlctl.vehicle import ParamValue, Vehicle
from rtlctl.vehicle.param_batch import ParamMessages, RawParamValue

_INITIAL_RTO_S = 0.5  # until a round trip is measured; MAVSDK uses the same
_MIN_RTO_S = 0.03
_MAX_RTO_S = 1.5
_MIN_GRACE_S = 0.015  # how long a lone answer waits for its partner (echo → read answer)
READ_TRIES = 6  # then an unanswered name is checked against the full list (see read_current)
# A vehicle that answers every write with another value, and never in a way that proves an
# echo (see judge_write), is taken to refuse after this many writes: the chance that this many
# PARAM_SETs are all lost while their reads get through is below 1e-4 even at 30 % loss.
MAX_CONTRADICTIONS = 8
# Answers MAVSDK's typed plugin may still cause after its call returned (its own resends).
_TYPED_ALLOWANCE = 4
# Every PX4 has it; read to put a batch in step when no parameter seen so far is free to.
_SYNC_FALLBACK = "MAV_SYS_ID"
# MAV_PARAM_TYPE of the integer widths ArduPilot has (UINT8 1, INT8 2, UINT16 3, INT16 4, …)
_INT_BITS = {1: 8, 2: 8, 3: 16, 4: 16, 5: 32, 6: 32}
_MAV_INT_TYPE = {8: 2, 16: 4, 32: 6}


def decode_param_value(value: RawParamValue,
                       encoding: ParamEncoding = PX4_BYTEWISE) -> WireValue | None:
    """A PARAM_VALUE → WireValue; None if it cannot be decoded exactly."""
    ptype = ParamType.from_mav_type(value.mav_type)
    if ptype is None and not isinstance(encoding, Bytewise) and value.mav_type in _INT_BITS:
        if not math.isfinite(value.raw) or value.raw != int(value.raw):
            return None
        return WireValue(value.name, ParamType.INT32,
                         int(encoding.decode(value.raw, ParamType.INT32)),
                         _INT_BITS[value.mav_type])  # C-cast INT8/INT16/UINT*
    if ptype is None:
        return None  # PX4 uses only INT32 and REAL32
    if ptype is ParamType.INT32:
        if not math.isfinite(value.raw):
            return None  # the bits did not survive JSON; read it with the typed call
        return WireValue(value.name, ptype, int(encoding.decode(value.raw, ptype)))
    return WireValue(value.name, ptype, encoding.decode(value.raw, ptype))


# ---------------------------------------------------------------- judging a write (pure)


class Verdict(Enum):
    PENDING = "pending"  # nothing decided yet: wait (or resend on the timer)
    VERIFIED = "verified"  # a read answer carries the wanted value
    REFUSED = "refused"  # the vehicle applied a PARAM_SET and kept another value
    NOT_TAKEN = "not-taken"  # settled at another value, refusal not proven: send the set again


def _last_set_index(slots: Sequence[bool]) -> int:
    for i in range(len(slots) - 1, -1, -1):
        if slots[i]:
            return i
    return -1


def settled(slots: Sequence[bool], lbs: Sequence[int]) -> bool:
    """Whether the latest answer was generated after every PARAM_SET sent was handled: it
    answers a request at or after the last PARAM_SET (its echo counts: it is sent after the set
    is applied), so nothing we sent can still change the value behind it."""
    return bool(lbs) and lbs[-1] >= _last_set_index(slots)


def proves_read_answer(slots: Sequence[bool], matches: Sequence[bool],
                       lbs: Sequence[int]) -> bool:
    """Whether one of the answers carrying the wanted value must be a read's answer.

    Answers i.. answer distinct requests at slot lbs[i] or later; at most one per PARAM_SET
    there can be an echo, so when the answers from i on — all carrying the wanted value, i.e.
    after the last one with another value — outnumber those PARAM_SETs, one is a read answer."""
    n = len(matches)
    first = n
    while first > 0 and matches[first - 1]:
        first -= 1
    return any(n - i > sum(slots[lbs[i]:]) for i in range(first, n))


def proves_refusal(slots: Sequence[bool], matches: Sequence[bool], lbs: Sequence[int]) -> bool:
    """Whether an echo carried another value — the vehicle handled our PARAM_SET and did not take
    the value (PX4 ignoring a wrong type, the sim's refuse-next-param): when the answers from i
    on carry another value more often than there are reads at slot lbs[i] or later, one of them
    answered a PARAM_SET."""
    n = len(matches)
    others = 0
    for i in range(n - 1, -1, -1):
        if not matches[i]:
            others += 1
            if others > sum(1 for s in slots[lbs[i]:] if not s):
                return True
    return False


def judge_write(slots: Sequence[bool], matches: Sequence[bool], lbs: Sequence[int],
                refusal_seen: bool, contradictions: int) -> Verdict:
    """The state of one parameter's write in this batch.

    `slots`: the requests sent, in order (True = PARAM_SET, False = PARAM_REQUEST_READ);
    `matches`: the fresh answers in arrival order (True = carries the wanted value); `lbs`: for
    each answer, the earliest slot it can answer (see `Job.lower_bound`).

    Sound as long as the link keeps order and nobody else writes the parameter meanwhile: a
    VERIFIED is backed by a read's answer, a REFUSED by an echo (or by MAX_CONTRADICTIONS
    settled answers with another value), and a lone answer with the old value — a lost
    PARAM_SET whose read got through — is NOT_TAKEN, which sends the write again."""
    if not matches:
        return Verdict.PENDING
    if matches[-1]:
        return Verdict.VERIFIED if proves_read_answer(slots, matches, lbs) else Verdict.PENDING
    if not settled(slots, lbs):
        return Verdict.PENDING  # a later PARAM_SET may still be applied
    if (refusal_seen or proves_refusal(slots, matches, lbs)
            or contradictions >= MAX_CONTRADICTIONS):
        return Verdict.REFUSED
    return Verdict.NOT_TAKEN


# ---------------------------------------------------------------- link state


@dataclass
class RttEstimator:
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

    @property
    def grace_s(self) -> float:
        if self.srtt_s is None:
            return 4 * _MIN_GRACE_S
        return min(self.rto_s, max(_MIN_GRACE_S, 0.25 * self.srtt_s))


@dataclass
class Ledger:
    """Which PARAM_VALUEs may still arrive for requests sent before the current batch.

    Every request gets a sequence number and waits in its name's queue until it is answered or
    known lost. The link keeps order, so an answer for X resolves X's oldest waiting request (it
    answers that one or a later one), and proves the vehicle handled every request sent before
    that one: those still waiting, of any name, were lost and are dropped. An answer counts for
    the current batch ("fresh") only when the request it resolves belongs to the batch, so a late
    answer to an earlier batch's request is never taken for a new one."""

    seq: int = 0
    waiting: dict[str, collections.deque[int]] = field(default_factory=dict)
    answered: set[str] = field(default_factory=set)  # names the vehicle is known to have
    batch_start: int | None = None  # None: between batches
    progress: int = 0  # the vehicle has handled every request up to this one
    batch: frozenset[str] = frozenset()
    owner: object = None  # the one BatchParams that counts arrivals (each sees every answer)
    sync_fallback: str = _SYNC_FALLBACK  # a name every vehicle of this family has

    def sent(self, name: str, count: int = 1) -> None:
        queue = self.waiting.get(name)
        if queue is None:
            queue = self.waiting[name] = collections.deque()
        for _ in range(count):
            self.seq += 1
            queue.append(self.seq)

    def known(self) -> list[str]:
        return sorted(self.answered | set(self.waiting))

    def begin(self, names: frozenset[str]) -> None:
        self.batch = names
        self.batch_start = self.seq + 1

    def add_to_batch(self, name: str) -> None:
        self.batch = self.batch | {name}

    def end(self) -> None:
        self.batch_start = None
        self.batch = frozenset()

    def in_step(self) -> bool:
        """No answer to a request from before the batch can still arrive."""
        start = self.batch_start
        return start is None or not any(q and q[0] < start for q in self.waiting.values())

    def sync_name(self) -> str | None:
        """A name the vehicle answers for with nothing waiting from before the batch: a read of
        it, sent first, puts the batch in step as soon as it is answered."""
        start = self.batch_start or 0
        for name in [*sorted(self.answered), self.sync_fallback]:
            queue = self.waiting.get(name)
            if name not in self.batch and not (queue and queue[0] < start):
                return name  # (the fallback, unanswered, keeps a queue and is not tried again)
        return None

    def arrived(self, name: str) -> int | None:
        """Account one arriving answer. Returns the request it resolves if that request
        belongs to the current batch (the answer is "fresh"), else None."""
        queue = self.waiting.get(name)
        if not queue:
            return None  # not asked for: somebody else's
        self.answered.add(name)
        resolved = queue.popleft()
        if resolved > self.progress:
            self.progress = resolved
            for other in self.waiting.values():  # sent before `resolved`: handled, so lost
                while other and other[0] < resolved:
                    other.popleft()
        start = self.batch_start
        if start is not None and resolved >= start and name in self.batch:
            return resolved
        return None


_LEDGERS: weakref.WeakKeyDictionary[Vehicle, Ledger] = weakref.WeakKeyDictionary()
_STATS: weakref.WeakKeyDictionary[Vehicle, RttEstimator] = weakref.WeakKeyDictionary()


# ---------------------------------------------------------------- the batch


@dataclass
class Job:
    """One parameter's requests and fresh answers in this batch. A plain read has no `want`."""

    name: str
    want: WireValue | None = None
    slots: list[bool] = field(default_factory=list)  # requests sent, True = PARAM_SET
    seqs: list[int] = field(default_factory=list)  # the ledger's number of each request
    got: list[WireValue] = field(default_factory=list)  # fresh answers, in arrival order
    matches: list[bool] = field(default_factory=list)  # got[i] carries the wanted value
    lbs: list[int] = field(default_factory=list)  # earliest slot got[i] can answer
    rounds: int = 0
    silent_rounds: int = 0  # sends since the last answer (the backoff exponent)
    first_sent: float = 0.0
    last_sent: float = 0.0
    next_due: float = 0.0
    refusal_seen: bool = False
    contradictions: int = 0
    verdict: Verdict = Verdict.PENDING
    done: bool = False

    def lower_bound(self, resolved: int, progress: int) -> int:
        """The earliest slot the answer just arrived can answer: after the previous answer's
        (answers keep the order of requests), and at or after both the request the ledger
        resolved with it and every request the vehicle is known to have handled before it."""
        floor = max(resolved, progress)
        i = self.lbs[-1] + 1 if self.lbs else 0
        while i < len(self.seqs) - 1 and self.seqs[i] < floor:
            i += 1
        return min(i, len(self.seqs) - 1)


class BatchParams:
    """`ParamTransport` for rtlctl.params.upload on one connected vehicle. Use as a context
    manager (or call close()) so the PARAM_VALUE subscription is released before disconnect."""

    def __init__(self, vehicle: Vehicle, *, encoding: ParamEncoding = PX4_BYTEWISE,
                 use_direct: bool = True, sync_name: str = _SYNC_FALLBACK) -> None:
        self._vehicle = vehicle
        self._encoding = encoding
        self._loop = asyncio.get_running_loop()
        # Both outlive this object: another BatchParams on the same connection must not take
        # this one's late answers for its own.
        self._stats = _STATS.setdefault(vehicle, RttEstimator())
        self._ledger = _LEDGERS.setdefault(vehicle, Ledger())
        self._ledger.owner = self
        self._ledger.sync_fallback = sync_name
        self._listener: Callable[[WireValue, int, float], bool] | None = None
        self._waiter: asyncio.Future[None] | None = None
        self._messages = ParamMessages.open(vehicle, self._on_values) if use_direct else None

    # -- lifecycle ----------------------------------------------------------------------
    def close(self) -> None:
        if self._ledger.owner is self:
            self._ledger.owner = None  # answers left uncounted stay waiting: safe
        messages, self._messages = self._messages, None
        if messages is not None:
            messages.close()

    def __enter__(self) -> BatchParams:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def pipelined(self) -> bool:
        return self._messages is not None

    @property
    def messages_sent(self) -> int:
        return 0 if self._messages is None else self._messages.messages_sent

    # -- receiving ----------------------------------------------------------------------
    def _drain(self) -> None:
        """Account every answer already delivered (they belong to earlier requests)."""
        if self._messages is not None:
            self._messages.drain()

    def _on_values(self, raws: list[RawParamValue]) -> None:
        changed = False
        now = self._loop.time()
        counting = self._ledger.owner is self
        for raw in raws:
            value = decode_param_value(raw, self._encoding)
            if value is None:
                continue
            resolved = self._ledger.arrived(value.name) if counting else None
            if self._listener is not None and resolved is not None:
                changed = self._listener(value, resolved, now) or changed
        waiter = self._waiter
        if changed and waiter is not None and not waiter.done():
            waiter.set_result(None)

    async def _sleep_until(self, deadline: float) -> None:
        """Until `deadline` (loop time) or the next answer that changes something."""
        fut: asyncio.Future[None] = self._loop.create_future()
        self._waiter = fut
        timer = self._loop.call_at(deadline, _resolve, fut)
        try:
            await fut
        finally:
            timer.cancel()
            self._waiter = None

    # -- sending ------------------------------------------------------------------------
    def _send_read(self, name: str) -> bool:
        if self._messages is None or not self._messages.send_read(name):
            return False
        self._ledger.sent(name)
        return True

    def _send_write(self, want: WireValue) -> bool:
        raw = self._encoding.encode(want.value, want.type)
        mav_type = want.type.mav_type
        if want.type is ParamType.INT32 and not isinstance(self._encoding, Bytewise):
            if to_float32(raw) != int(want.value):
                return False  # beyond 2^24 a float32 is not exact (validation refuses it)
            mav_type = _MAV_INT_TYPE.get(want.int_bits, mav_type)  # ignored by ArduPilot
        if self._messages is None or not self._messages.send_write(
                want.name, raw, mav_type):
            return False  # e.g. a bytewise INT32 whose bits are a NaN: not expressible in JSON
        self._ledger.sent(want.name)
        return True

    async def _run(self, jobs: list[Job], patience_s: float,
                   max_read_tries: int | None = None) -> list[str]:
        """Drive every job to a verdict, resending what is open, until all are done or
        `patience_s` passes with no answer at all. Returns the names that could not be sent.

        A write sends PARAM_SET + PARAM_REQUEST_READ together; after an answer that decides
        nothing yet (an echo whose read answer is lost, say) it waits a fraction of a round
        trip for the partner answer, then sends only what is still needed: the read alone
        once the vehicle reported the new value or proved a refusal, both again otherwise.
        With `max_read_tries`, a read stops after that many sends if the link is evidently
        alive (a "canary" name, asked again with each resend, answered after the last send):
        PX4 never answers for a name it lacks.
        """
        run = _Run(self, jobs, patience_s, max_read_tries)
        self._ledger.owner = self
        self._drain()  # answers already here belong to earlier requests: account them first
        run.begin()
        self._listener = run.on_answer
        try:
            run.send_first()
            while await run.step():
                pass
        finally:
            self._listener = None
            self._ledger.end()
        return run.unsendable

    # -- ParamTransport -----------------------------------------------------------------
    async def read(self, names: Sequence[str], *, patience_s: float) -> dict[str, WireValue]:
        jobs = [Job(n) for n in dict.fromkeys(names)]
        unsendable = await self._run(jobs, patience_s, max_read_tries=READ_TRIES)
        results = {j.name: j.got[0] for j in jobs if j.got}
        if unsendable:
            got = await asyncio.gather(*(self._typed_read(n) for n in unsendable))
            results.update({g.name: g for g in got if g is not None})
        return results

    async def write(self, values: Sequence[WireValue], *, patience_s: float) -> WriteResult:
        jobs = [Job(v.name, want=v) for v in values]
        unsendable = await self._run(jobs, patience_s)
        echoes: dict[str, WireValue] = {}
        readback: dict[str, WireValue] = {}
        for j in jobs:
            if j.verdict in (Verdict.VERIFIED, Verdict.REFUSED):
                readback[j.name] = j.got[-1]  # known to be what the vehicle holds
            elif j.got and (j.matches[-1] or settled(j.slots, j.lbs)):
                # What the vehicle last reported: another value it is known to hold, or the
                # new value without a read answer to back it (upload.py counts that unknown).
                echoes[j.name] = j.got[-1]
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
        for name in self._ledger.known():  # MAVSDK's re-requests may be answered late
            self._ledger.sent(name)
        everything = await self._vehicle.get_all_params()
        return {n: _wire(p) for n, p in everything.items()}

    # -- typed fallback -----------------------------------------------------------------
    async def _typed_read(self, name: str) -> WireValue | None:
        self._ledger.sent(name, _TYPED_ALLOWANCE)
        try:
            return _wire(await self._vehicle.get_param(name))
        except RtlctlError:
            return None

    async def _typed_write(self, value: WireValue) -> WireValue | None:
        self._ledger.sent(value.name, _TYPED_ALLOWANCE)
        try:
            await self._vehicle.set_param(value.name, value.value, value.type)
        except RtlctlError:
            return await self._typed_read(value.name)
        return value  # MAVSDK checked the echo's value and type


class _Run:
    """One `BatchParams._run`, as named steps: begin (put the batch in step), send_first (the
    burst), then `step` until every job is done or the patience is spent — each step resends
    what is due and sleeps until the next due time or an answer that matters.

    The state lives here, shared by the coroutine and `on_answer` (called for every fresh
    answer as it arrives, on the same loop), as PX4's navigator shares its state between modes.
    """

    def __init__(self, batch: BatchParams, jobs: list[Job], patience_s: float,
                 max_read_tries: int | None) -> None:
        self._batch = batch
        self._loop = batch._loop
        self._stats = batch._stats
        self._ledger = batch._ledger
        self._jobs = jobs
        self._by_name = {j.name: j for j in jobs}
        self._patience_s = patience_s
        self._max_read_tries = max_read_tries
        self.unsendable: list[str] = []
        self._last_progress = self._loop.time()
        self._last_alive = 0.0
        self._canary: str | None = None  # a read answered: asked again to prove the link alive
        self._open_count = len(jobs)
        self._sleeping_until = math.inf  # the coroutine's wake-up; answers wake it if needed
        self._sync: str | None = None

    # -- the steps ------------------------------------------------------------------------
    def begin(self) -> None:
        """Open the batch; while answers to earlier batches may still come, read a sync name
        first so the batch is in step as soon as it is answered (see `Ledger.sync_name`)."""
        ledger = self._ledger
        ledger.begin(frozenset(self._by_name))
        self._sync = None if ledger.in_step() else ledger.sync_name()
        if self._sync is not None:
            ledger.add_to_batch(self._sync)

    def send_first(self) -> None:
        """The burst: the sync read, then every job's requests at once."""
        now = self._loop.time()
        if self._sync is not None:
            self._batch._send_read(self._sync)
        for job in self._jobs:
            if not self._send(job, now, with_set=job.want is not None):
                self._finish(job)
                self.unsendable.append(job.name)

    async def step(self) -> bool:
        """Resend what is due, then sleep; False once every job is done or patience ran out."""
        now = self._loop.time()
        open_jobs = [j for j in self._jobs if not j.done]
        if not open_jobs or now - self._last_progress >= self._patience_s:
            return False
        due = self._due(open_jobs, now)
        if due:
            self._send_marker()
            for job in due:
                self._resend(job, now)
            if self._canary is not None:
                self._batch._send_read(self._canary)
        open_jobs = [j for j in open_jobs if not j.done]
        if not open_jobs:
            return False
        deadline = min(min(j.next_due for j in open_jobs),
                       self._last_progress + self._patience_s)
        self._sleeping_until = max(deadline, now + 0.0002)
        await self._batch._sleep_until(self._sleeping_until)
        self._sleeping_until = math.inf
        return True

    def _due(self, open_jobs: list[Job], now: float) -> list[Job]:
        """The jobs to resend now; a read the vehicle evidently will not answer is finished."""
        due = []
        for job in open_jobs:
            if job.next_due > now:
                continue
            if (job.want is None and self._max_read_tries is not None
                    and job.rounds >= self._max_read_tries and self._last_alive > job.last_sent):
                self._finish(job)  # the vehicle answers others, not this one
                continue
            due.append(job)
        return due

    # -- answers --------------------------------------------------------------------------
    def on_answer(self, value: WireValue, resolved: int, t: float) -> bool:
        """Takes one fresh answer; True if the coroutine must wake for it."""
        if self._canary is not None and value.name == self._canary:
            self._last_alive = t
        job = self._by_name.get(value.name)
        if job is None or job.done:
            return False
        self._last_progress = self._last_alive = t
        if job.rounds == 1 and not job.got:
            self._stats.sample(t - job.first_sent)
        job.silent_rounds = 0
        job.lbs.append(job.lower_bound(resolved, self._ledger.progress))
        job.got.append(value)
        if job.want is None:
            if self._max_read_tries is not None and self._canary is None:
                self._canary = job.name
            return self._finish(job)
        return self._judge(job, value, job.want, t)

    def _judge(self, job: Job, value: WireValue, want: WireValue, t: float) -> bool:
        """A write's answer: its verdict, or when to look again (True: wake the coroutine)."""
        job.matches.append(_same(value, want))
        if not job.refusal_seen and proves_refusal(job.slots, job.matches, job.lbs):
            job.refusal_seen = True
        job.verdict = judge_write(job.slots, job.matches, job.lbs, job.refusal_seen,
                                  job.contradictions)
        if job.verdict in (Verdict.VERIFIED, Verdict.REFUSED):
            return self._finish(job)
        grace_s = self._stats.grace_s
        if job.matches[-1] or job.verdict is Verdict.NOT_TAKEN:
            # Give the partner answer (echo → read answer) a moment, then resend.
            job.next_due = t + grace_s
        else:  # another value, but a later PARAM_SET may still land: wait for it
            job.next_due = max(job.next_due, t + grace_s)
        return job.next_due < self._sleeping_until

    def _finish(self, job: Job) -> bool:
        job.done = True
        self._open_count -= 1
        return self._open_count == 0  # wake the coroutine only for the last one

    # -- sending --------------------------------------------------------------------------
    def _send(self, job: Job, t: float, with_set: bool) -> bool:
        ledger = self._ledger
        ok = True
        if with_set:
            assert job.want is not None
            ok = self._batch._send_write(job.want)
            if ok:
                job.slots.append(True)
                job.seqs.append(ledger.seq)
        if ok:
            ok = self._batch._send_read(job.name)
            if ok:
                job.slots.append(False)
                job.seqs.append(ledger.seq)
        if ok:
            job.rounds += 1
            job.silent_rounds += 1
            if job.rounds == 1:
                job.first_sent = t
            job.last_sent = t
            backoff = 1.3 ** (job.silent_rounds - 1)
            job.next_due = t + min(_MAX_RTO_S, self._stats.rto_s * backoff)
        return ok

    def _resend(self, job: Job, t: float) -> None:
        """Send what can still tell us something: the read alone once the vehicle reported
        the new value, proved a refusal or may still apply an earlier set (more answers settle
        it, see `settled`); the set again when nothing came back or the vehicle settled at
        another value without proving a refusal (a lost PARAM_SET)."""
        if job.want is None or job.refusal_seen or (job.matches and (
                job.matches[-1] or not settled(job.slots, job.lbs))):
            self._send(job, t, with_set=False)
            return
        if job.verdict is Verdict.NOT_TAKEN:
            job.contradictions += 1
            job.verdict = Verdict.PENDING
        self._send(job, t, with_set=True)

    def _send_marker(self) -> None:
        """A read sent ahead of a resend round: its answer shows how far the vehicle got,
        which places the answers behind it (see `Job.lower_bound`) — the sync name while
        earlier batches may still be answered, else a parameter already done."""
        sync = self._sync
        name = sync if sync is not None and not self._ledger.in_step() else next(
            (j.name for j in self._jobs if j.done and j.got), None)
        if name is not None:
            self._batch._send_read(name)


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


def _same(got: WireValue, want: WireValue) -> bool:
    if got.type is not want.type:
        return False
    if want.type is ParamType.INT32:
        return int(got.value) == int(want.value)
    return math.isclose(float(got.value), to_float32(float(want.value)), rel_tol=1e-6,
                        abs_tol=1e-12)


def _wire(p: ParamValue) -> WireValue:
    return WireValue(p.name, ParamType(p.type), p.value)
