"""`open_fleet()` (behind rtlctl.vehicle.connect_fleet) and `Fleet`: every vehicle on one link, on
one Mavsdk and one event loop.

One MAVSDK instance hears every system on the connection (`subscribe_on_new_system`,
`get_systems`); each `Vehicle` wraps one `System` with its own plugins, so a fleet costs what its
vehicles cost — no thread or polling loop per vehicle.

Opening a link listens until the choice between "one vehicle", "several: say which" and "these"
can be made on everyone who answered, and until two sources claiming one system id would have
been caught (rtlctl.base.duplicates) — before anything but read-only requests is sent. How long that
takes is decided by what was heard, not by a fixed wait:

- MAVSDK lists a system on its first message from component 1; PX4 streams dozens of messages,
  ATTITUDE and GLOBAL_POSITION_INT several times a second, so every streaming vehicle on the
  link is heard within a fraction of a second, long before its next 1 Hz HEARTBEAT. The
  HEARTBEAT (which autopilot, which vehicle type) is asked for at once with
  MAV_CMD_REQUEST_MESSAGE instead of waited for.
- A system is judged when its sequence numbers decided (UDP and serial links, whose frames the
  relay counts: base/seqsources.py) or, elsewhere, its boot clock has been heard often enough
  (`SourceWatch.judged`), and its HEARTBEAT has come; a PX4 is asked for its clock messages a
  few times (PROBED_MESSAGES) rather than waited for; the listen ends when every system that
  could be chosen is judged and at least QUIET_S has passed since the link opened (on a relayed
  link: since its port was bound, before MAVSDK loaded — rtlctl.vehicle.opening — and once
  every autopilot the relay has passed on is listed), so that a second vehicle streaming like
  the first has been heard too.
- Thin evidence falls back to the full heartbeat period: a system that streams no boot clock, or
  whose HEARTBEAT never answers the request, is judged after MIN_LISTEN_S of its own and SETTLE_S
  from the link opening, as is every `--all` (the whole fleet is the point there) — except with
  `stragglers` (`return --all --yes`, an emergency): chosen on evidence, and whoever is first
  heard in the rest of the period comes from `Fleet.stragglers()`, judged the same way.

The blind spot of the short listen: a second vehicle that sends nothing but its 1 Hz HEARTBEAT
can be missed by a command without --sysid/--all; with --all it cannot.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncGenerator, AsyncIterator, Callable, Iterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

from mavsdk.asyncio import Mavsdk
from mavsdk.exceptions import ConnectionError as MavsdkConnectionError

from rtlctl.base.duplicates import CLOCK_STREAMS, SourceWatch, duplicate_message
from rtlctl.base.errors import NoVehicleError, RtlctlError, SigningError
from rtlctl.base.mavmodes import MAV_AUTOPILOT_PX4
from rtlctl.base.selection import Selection, choose
from rtlctl.base.seqsources import SeqEvidence
from rtlctl.vehicle._threads import call_blocking, install_default_executor, reserve_threads
from rtlctl.vehicle.connection import (
    MSG_ID_AUTOPILOT_VERSION,
    REFUSAL_STREAMS,
    Vehicle,
    forwarding_off,
    no_vehicle_error,
    quiet_configuration,
)
from rtlctl.vehicle.requests import request_message
from rtlctl.vehicle.signing.gate import key_refuses_all, refuse_unkeyed, signing_refused
from rtlctl.vehicle.signing.relay import SigningRelay
from rtlctl.vehicle.sockbuf import enlarge_receive_buffer
from rtlctl.vehicle.urls import cannot_open

SETTLE_S = 1.1  # from opening the link: every vehicle present has sent a HEARTBEAT by then
MIN_LISTEN_S = 0.6  # per system, when its boot clock is too sparse to judge by samples
MIN_SEQ_SPAN_S = 0.15  # per system, before its sequence numbers alone may judge it
QUIET_S = 0.25  # from opening the link: any other streaming vehicle has been heard by then
_POLL_S = 0.02
MSG_ID_HEARTBEAT = 0
# Asked of a PX4 a few times, PROBE_GAP_S apart, instead of waiting for CLOCK_STREAMS at their
# rates: PX4 answers from the same uORB subscription that feeds the stream (so one PX4's clock
# never repeats), and a second source answers every ask too. Not asked of ArduPilot, which
# stamps the millisecond a message leaves (an asked and a streamed one can share it).
PROBED_MESSAGES = (30, 33)  # ATTITUDE, GLOBAL_POSITION_INT
PROBE_ROUNDS = 8
PROBE_GAP_S = 0.015
STEP_ASIDE_WAIT_S = 1.1  # a heartbeat period: the vehicle's next message after the handover


class DuplicateSourceError(NoVehicleError):
    """Two sources answer as one system id: no single vehicle can be addressed (exit 3)."""


class Fleet:
    """The vehicles chosen on one link, in system-id order (or the order of --sysid)."""

    def __init__(
        self,
        url: str,
        mavsdk: Mavsdk,
        vehicles: list[Vehicle],
        heard: tuple[int, ...],
        listened_s: float = 0.0,
        on_evidence: bool = False,
    ):
        self.url = url
        self.mavsdk = mavsdk
        self.vehicles = vehicles
        self.heard = heard  # every autopilot system id that answered, ascending
        self.listened_s = listened_s  # from opening the link to the choice
        self.on_evidence = on_evidence  # the listen ended on what was heard, not its full length
        self._late: _LateListen | None = None  # open_fleet(stragglers=True) sets it

    async def stragglers(self) -> AsyncGenerator[Straggler, None]:
        """Autopilots first heard after the choice, until one heartbeat period from the link's
        opening (SETTLE_S): `--all` chosen on evidence (open_fleet(stragglers=True)) must not
        leave out a vehicle that sends only its 1 Hz HEARTBEAT. Each comes with the problem
        that keeps it from being commanded (two sources on its id, a signing vehicle without
        the key), or none. Nothing when the listen was the whole heartbeat period."""
        if self._late is None:
            return
        async for straggler in self._late.run():
            if straggler.vehicle is not None:
                self.vehicles.append(straggler.vehicle)
            yield straggler

    def __iter__(self) -> Iterator[Vehicle]:
        return iter(self.vehicles)

    def __len__(self) -> int:
        return len(self.vehicles)

    @property
    def sysids(self) -> tuple[int, ...]:
        return tuple(v.sysid for v in self.vehicles)


@dataclass(frozen=True)
class Straggler:
    """An autopilot first heard after the fleet was chosen (Fleet.stragglers)."""

    sysid: int
    vehicle: Vehicle | None  # None when `problem` keeps it from being commanded
    problem: RtlctlError | None = None


class _LateListen:
    """The rest of the heartbeat period after `--all` was chosen on evidence: discovery goes
    on, and each autopilot heard in it is judged as the first ones were."""

    def __init__(self, discovery: _Discovery, url: str, opened_s: float,
                 known: set[int], relay: SigningRelay | None) -> None:
        self.discovery, self.url, self.opened_s = discovery, url, opened_s
        self.known = set(known)
        self.relay = relay

    async def run(self) -> AsyncGenerator[Straggler, None]:
        discovery = self.discovery
        end_s = self.opened_s + SETTLE_S
        try:
            while True:
                await discovery.refresh()
                now = time.monotonic()
                # First heard within the period (not after it, as the full listen would not
                # have heard it either): waited for until judged, MIN_LISTEN_S at most.
                waiting = sorted(s for s in set(discovery.vehicles) - self.known
                                 if discovery.found_at[s] <= end_s)
                for sysid in waiting:
                    if discovery.judged(sysid, now, self.opened_s):
                        self.known.add(sysid)
                        yield self._judged(sysid)
                if now >= end_s and not set(waiting) - self.known:
                    return
                discovery.changed.clear()
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(discovery.changed.wait(), _POLL_S)
        finally:
            discovery.stop_watching()

    def _judged(self, sysid: int) -> Straggler:
        vehicle = self.discovery.vehicles[sysid]
        if self.relay is not None:
            try:
                refuse_unkeyed(self.url, self.relay, (sysid,))
            except SigningError as exc:
                return Straggler(sysid, None, exc)
        cause = self.discovery.duplicate_cause(sysid)
        if cause is not None:
            return Straggler(sysid, None,
                             DuplicateSourceError(duplicate_message(sysid, cause, self.url)))
        reserve_threads(len(self.known))
        vehicle.link_stats = self.relay.stats if self.relay is not None else None
        return Straggler(sysid, vehicle)


class _Discovery:
    """Systems as MAVSDK finds them, each wrapped in a Vehicle at once (telemetry starts
    caching from the first moment) with a SourceWatch fed from its boot clock and heartbeats."""

    def __init__(self, url: str, mavsdk: Mavsdk, sequences: SeqEvidence | None = None,
                 first_heard_s: dict[int, float] | None = None) -> None:
        self.url = url
        self.mavsdk = mavsdk
        self.sequences = sequences  # the relay's, on UDP and serial links
        self.first_heard_s = first_heard_s if first_heard_s is not None else {}  # the relay's
        self.vehicles: dict[int, Vehicle] = {}
        self.found_at: dict[int, float] = {}
        self.watches: dict[int, SourceWatch] = {}
        self._clock_handles: list[tuple[Any, Any]] = []
        self._probes: dict[int, tuple[int, float]] = {}  # sysid → (rounds asked, last ask)
        self.changed = asyncio.Event()
        loop = asyncio.get_running_loop()

        def on_new(_user_data: Any) -> None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self.changed.set)

        self._new_handle = mavsdk._mavsdk.subscribe_on_new_system(on_new)

    async def refresh(self) -> None:
        systems = await call_blocking(self.mavsdk._mavsdk.get_systems)
        for raw in systems:
            try:
                if not raw.has_autopilot():
                    continue
                sysid = int(raw.get_system_id())
            except Exception:
                continue
            if sysid in self.vehicles:
                continue
            from mavsdk.asyncio import System

            vehicle = Vehicle(self.url, self.mavsdk, System(raw), sysid)
            self.vehicles[sysid] = vehicle
            self.found_at[sysid] = time.monotonic()
            watch = SourceWatch(sysid)
            self.watches[sysid] = watch
            direct = vehicle._telemetry.direct
            for stream in CLOCK_STREAMS:
                handle = direct.subscribe_message(stream, _clock_cb(watch, stream, sysid))
                self._clock_handles.append((direct, handle))
            if vehicle._telemetry.heartbeat is None:
                request_message(direct, sysid, MSG_ID_HEARTBEAT)  # not wait 1 s
            # Read-only asks, answered while the listen goes on: what a command's checks
            # read first (who it is, and the state a refusal needs) is there when it ends.
            request_message(direct, sysid, MSG_ID_AUTOPILOT_VERSION)
            vehicle._telemetry.request_messages(REFUSAL_STREAMS)
        now = time.monotonic()
        for sysid, vehicle in self.vehicles.items():
            telemetry = vehicle._telemetry
            if not telemetry.rates_decided and telemetry.heartbeat is not None:
                telemetry.request_streams()  # ArduPilot streams nothing until asked
            self._probe(sysid, vehicle, now)

    def _probe(self, sysid: int, vehicle: Vehicle, now: float) -> None:
        hb = vehicle._telemetry.heartbeat
        if hb is None or hb.autopilot != MAV_AUTOPILOT_PX4 or self.watches[sysid].judged():
            return
        rounds, last_s = self._probes.get(sysid, (0, 0.0))
        if rounds >= PROBE_ROUNDS or now - last_s < PROBE_GAP_S:
            return
        for msg_id in PROBED_MESSAGES:
            request_message(vehicle._telemetry.direct, sysid, msg_id)
        self._probes[sysid] = (rounds + 1, now)

    def judged(self, sysid: int, now: float, opened_s: float) -> bool:
        """Heard long enough that `duplicate_cause` means something, and its type is known."""
        listened_s = now - self.found_at[sysid]
        if self.vehicles[sysid]._telemetry.heartbeat is not None and self._heard_enough(sysid):
            return True
        return listened_s >= MIN_LISTEN_S and now - opened_s >= SETTLE_S

    def _heard_enough(self, sysid: int) -> bool:
        """The sequence numbers decided (where the relay counts them, over MIN_SEQ_SPAN_S
        from the relay's first frame of `sysid`), or the boot clock did: whichever is first,
        so the listen is never longer than the clock alone made it."""
        if self.sequences is not None and self.sequences.verdict(sysid) is not None:
            since_s = self.first_heard_s.get(sysid, self.found_at[sysid])
            if time.monotonic() - since_s >= MIN_SEQ_SPAN_S:
                return True
        return self.watches[sysid].judged()

    def stop_watching(self) -> None:
        """Release the settle-window subscriptions (the vehicles' own stay)."""
        for direct, handle in self._clock_handles:
            with contextlib.suppress(Exception):
                direct.unsubscribe_message(handle)
        self._clock_handles.clear()
        with contextlib.suppress(Exception):
            self.mavsdk._mavsdk.unsubscribe_on_new_system(self._new_handle)

    def duplicate_cause(self, sysid: int) -> str | None:
        """Why two sources claim `sysid`, or None. The sequence numbers decide where the relay
        heard enough of them: a rate, a clock speed or copies cannot fake one counter, nor two
        interleaved counters with different messages. Elsewhere (TCP) the boot clock does."""
        if self.sequences is not None and self.sequences.verdict(sysid) is not None:
            return self.sequences.cause(sysid)
        watch = self.watches[sysid]
        for t in self.vehicles[sysid]._telemetry.heartbeat_times():
            if t >= self.found_at[sysid] - 1.0:
                watch.heartbeat(t)
        return watch.cause()


def _clock_cb(watch: SourceWatch, stream: str, sysid: int) -> Callable[[Any, Any], None]:
    def on_message(msg: Any, _user_data: Any) -> None:
        try:
            if msg.system_id != sysid or msg.component_id != 1:
                return
            fields = msg.fields_json
            watch.clock_sample(stream, int(json.loads(fields)["time_boot_ms"]),
                               payload=fields, arrival_s=time.monotonic())
        except Exception:
            pass  # never raise into MAVSDK

    return on_message


async def _settle(
    discovery: _Discovery,
    selection: Selection,
    opened_s: float,
    timeout_s: float,
    relay: SigningRelay | None = None,
    *,
    whole_period: bool = False,
) -> bool:
    """Listen until every system that could be chosen is judged (see the module docstring); for
    --sysid also until those ids answered, with `whole_period` (--all) a whole heartbeat period
    (bounded by --timeout)."""
    deadline_s = opened_s + max(timeout_s, SETTLE_S)
    while True:
        await discovery.refresh()
        now = time.monotonic()
        heard = set(discovery.vehicles)
        wanted = set(selection.sysids) <= heard
        candidates = (set(selection.sysids) & heard) if selection.sysids else heard
        judged = all(discovery.judged(s, now, opened_s) for s in candidates)
        waited_s = now - opened_s
        long_enough = waited_s >= (SETTLE_S if whole_period else QUIET_S)
        if heard and wanted and judged and long_enough and _all_listed(relay, heard, waited_s):
            return waited_s < SETTLE_S
        if now >= deadline_s or (not heard and relay is not None and key_refuses_all(relay)
                                 and waited_s >= SETTLE_S):
            return False
        discovery.changed.clear()
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(discovery.changed.wait(), _POLL_S)


def _all_listed(relay: SigningRelay | None, heard: set[int], waited_s: float) -> bool:
    """Everything the link brought until now has reached discovery: the listen is measured on
    the relay's clock (from the bind), and datagrams the kernel kept while MAVSDK loaded must
    not still be on their way when it ends. A sender MAVSDK never lists (not an autopilot after
    all) holds the listen to its full length, as thin evidence does."""
    if relay is None:
        return True
    relay.drain_now()
    return relay.autopilot_sysids() <= heard or waited_s >= SETTLE_S


async def _add_connection(mavsdk: Mavsdk, url: str) -> Any:
    """Open the link (returns its handle); a cancel (Ctrl-C) waits for MAVSDK to finish opening
    it, because destroy() while add_any_connection still runs on its thread crashes the
    process."""
    opening = asyncio.ensure_future(call_blocking(
        mavsdk._mavsdk.add_any_connection_with_handle_and_forwarding, url, forwarding_off()))
    try:
        return await asyncio.shield(opening)
    except asyncio.CancelledError:
        while not opening.done():
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.wait({opening})
        if not opening.cancelled():
            opening.exception()  # retrieved: the command is stopping, a failure here is moot
        raise


async def _step_aside(url: str, mavsdk: Mavsdk, relay: SigningRelay, raw: Any,
                      vehicles: list[Vehicle]) -> None:
    """Without a key, once no chosen vehicle signs: MAVSDK takes the link itself and the relay
    leaves, so that a link without a key costs what a direct one does (otherwise every datagram
    is read and handed over in Python, and every send calls back into it). With a key, once the
    relay has gone inline (SigningRelay.go_inline): MAVSDK takes the port the same way, and its
    socket calls verify and sign (no thread between the link and MAVSDK). The port is handed over
    within a millisecond; until the vehicle's next message MAVSDK's udpin does not know where
    to answer, so this waits for one (a streaming vehicle sends dozens a second), at most a
    heartbeat period, before the command's first write."""
    loop = asyncio.get_running_loop()
    heard = asyncio.Event()
    sysids = {v.sysid for v in vehicles}

    def on_message(msg: Any, _user_data: Any) -> None:
        try:
            if msg.system_id in sysids:
                loop.call_soon_threadsafe(heard.set)
        except Exception:
            pass  # never raise into MAVSDK (a closed loop at exit)

    if relay.is_open:  # inline, the relay has closed its socket already and stays
        relay.close()
    try:
        await _add_connection(mavsdk, url)  # MAVSDK's own now; destroy() removes it
    except (MavsdkConnectionError, ConnectionError) as exc:
        raise cannot_open(url, str(exc).rsplit(":", 1)[-1].strip()) from None
    mavsdk._mavsdk.remove_connection(raw)
    enlarge_receive_buffer(url)
    handles = [(v._telemetry.direct, v._telemetry.direct.subscribe_message("", on_message))
               for v in vehicles[:1]]
    try:
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(heard.wait(), STEP_ASIDE_WAIT_S)
    finally:
        for plugin, handle in handles:
            with contextlib.suppress(Exception):
                plugin.unsubscribe_message(handle)


@asynccontextmanager
async def open_fleet(
    url: str, timeout_s: float, selection: Selection,
    relay: tuple[SigningRelay, str] | None, *, step_aside: bool = True,
    stragglers: bool = False,
) -> AsyncIterator[Fleet]:
    """`connect_fleet` (rtlctl.vehicle.opening, which has bound the link and owns `relay`)
    once MAVSDK is loaded: open MAVSDK on the relay (raw://; or on `url` itself, TCP),
    listen, choose, yield. `stragglers` (with --all): choose on evidence as for one vehicle and
    hand whoever is first heard later in the heartbeat period to `Fleet.stragglers`."""
    late = stragglers and selection.all
    loop = asyncio.get_running_loop()
    install_default_executor(loop)
    mavsdk = Mavsdk(quiet_configuration())
    discovery: _Discovery | None = None
    try:
        try:
            raw = await _add_connection(mavsdk, relay[1] if relay is not None else url)
        except (MavsdkConnectionError, ConnectionError) as exc:
            raise cannot_open(url, str(exc).rsplit(":", 1)[-1].strip()) from None
        link = relay[0] if relay is not None else None
        if link is not None:
            link.attach(mavsdk._mavsdk)
        opened_s = link.opened_s if link is not None else time.monotonic()
        enlarge_receive_buffer(url)
        discovery = (_Discovery(url, mavsdk, link.sequences, link.first_heard_s)
                     if link is not None else _Discovery(url, mavsdk))
        on_evidence = await _settle(discovery, selection, opened_s, timeout_s, link,
                                    whole_period=selection.all and not late)
        listened_s = time.monotonic() - opened_s
        if not (late and on_evidence):
            discovery.stop_watching()
        if not discovery.vehicles:
            refused = signing_refused(url, link) if link is not None else None
            raise refused or no_vehicle_error(url, timeout_s)
        heard = tuple(sorted(discovery.vehicles))
        chosen = choose(selection, heard, url)
        if link is not None:
            refuse_unkeyed(url, link, chosen)
        for sysid in chosen:
            cause = discovery.duplicate_cause(sysid)
            if cause is not None:
                raise DuplicateSourceError(duplicate_message(sysid, cause, url))
        for sysid in heard:
            if sysid not in chosen:
                discovery.vehicles[sysid].close()
        reserve_threads(len(chosen))
        for sysid in chosen:
            discovery.vehicles[sysid].link_stats = link.stats if link is not None else None
        if step_aside and link is not None and (
                link.can_step_aside() or (not (late and on_evidence) and link.go_inline())):
            await _step_aside(url, mavsdk, link, raw,
                              [discovery.vehicles[s] for s in chosen])
        elif link is not None:
            link.run_on_thread(allow_native=not (late and on_evidence))
        fleet = Fleet(url, mavsdk, [discovery.vehicles[s] for s in chosen], heard, listened_s,
                      on_evidence)
        if late and on_evidence:
            fleet._late = _LateListen(discovery, url, opened_s, set(heard), link)
        yield fleet
    finally:
        if discovery is not None:
            discovery.stop_watching()
            for vehicle in discovery.vehicles.values():
                vehicle.close()
        if relay is not None:
            relay[0].detach()  # its thread hands MAVSDK nothing more
        mavsdk.destroy()
