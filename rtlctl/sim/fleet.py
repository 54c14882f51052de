"""`rtlctl sim --fleet N`: N independent simulated vehicles in one process and one thread.

Each vehicle is a whole `Simulator` (its own parameters, autopilot, faults, sockets and MAVLink
sequence numbers, so to a ground station it is a separate vehicle on the same ports); the fleet
only drives them all from one selector loop, so twenty vehicles cost twenty vehicles' work and
no threads. Vehicle k (k = 0..N-1) has system id `sysid + k` and its home on a 5 m grid beside
the first one's.

Control lines: `@ID LINE` goes to the vehicle with that system id, `@* LINE` to every vehicle
(one reply line: a JSON object keyed by system id holding each vehicle's reply — parsed JSON
for `state`/`stats`, else the reply text), and a line without `@` to the first vehicle — so
everything written for one vehicle works unchanged.
"""

from __future__ import annotations

import json
import math
import random
import selectors
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from rtlctl.sim.config import SimConfig
from rtlctl.sim.simulator import Simulator, _print_line

HOME_SPACING_M = 5.0
HOME_COLUMNS = 5
MAX_FLEET = 250
_EARTH_M_PER_DEG = 111_320.0
SPREAD_UP_M = (20.0, 40.0)  # altitude range of `random:R` starts, above home
SPREAD_FORMS = "random:RADIUS_M (uniform in a disc, 20-40 m up) or ring:RADIUS_M (30 m up)"


@dataclass(frozen=True)
class Spread:
    """How a fleet starts in the air when no `--start` per vehicle is given."""

    kind: str  # "random" | "ring"
    radius_m: float


def parse_spread(text: str) -> Spread:
    """'random:300' → Spread; ValueError naming the accepted forms."""
    kind, sep, radius = text.partition(":")
    try:
        radius_m = float(radius)
    except ValueError:
        radius_m = math.nan
    if not sep or kind not in ("random", "ring") or not 0 < radius_m <= 50_000:
        raise ValueError(f"--spread {text!r}: expected {SPREAD_FORMS}, radius in (0, 50000]")
    return Spread(kind, radius_m)


def home_offset_m(index: int) -> tuple[float, float]:
    """North, east of vehicle `index`'s home from the first one's: a 5 m grid, 5 columns."""
    row, col = divmod(index, HOME_COLUMNS)
    return row * HOME_SPACING_M, col * HOME_SPACING_M


def offset_home(
    home: tuple[float, float, float], north_m: float, east_m: float
) -> tuple[float, float, float]:
    lat, lon, alt = home
    dlat = north_m / _EARTH_M_PER_DEG
    dlon = east_m / (_EARTH_M_PER_DEG * max(math.cos(math.radians(lat)), 1e-6))
    return lat + dlat, lon + dlon, alt


def spread_starts(spread: Spread, count: int, seed: int) -> list[tuple[float, float, float]]:
    """Airborne starts (north, east, up from each vehicle's own home), repeatable by seed."""
    rng = random.Random(seed)
    starts = []
    for k in range(count):
        if spread.kind == "ring":
            theta = 2 * math.pi * k / count
            r, up = spread.radius_m, 30.0
        else:
            theta = rng.uniform(0, 2 * math.pi)
            r = spread.radius_m * math.sqrt(rng.random())
            up = rng.uniform(*SPREAD_UP_M)
        starts.append((round(r * math.cos(theta), 1), round(r * math.sin(theta), 1), round(up, 1)))
    return starts


def vehicle_configs(
    base: SimConfig,
    count: int,
    starts: Sequence[tuple[float, float, float]] = (),
    spread: Spread | None = None,
) -> list[SimConfig]:
    """One SimConfig per vehicle; ValueError for a count, start list or id range that cannot be."""
    if not 1 <= count <= MAX_FLEET:
        raise ValueError(f"--fleet {count}: expected 1..{MAX_FLEET} vehicles")
    if base.sysid + count - 1 > 255:
        raise ValueError(
            f"--fleet {count} from --sysid {base.sysid}: system ids would pass 255; "
            "use a lower --sysid or fewer vehicles"
        )
    if starts and spread is not None:
        raise ValueError("--start and --spread: give one of them (the spread places every start)")
    if len(starts) not in (0, 1, count):
        raise ValueError(
            f"--start given {len(starts)} times for {count} vehicles: give it once (the same "
            "offset from each home), once per vehicle, or use --spread"
        )
    if count > 1 and base.params_file is not None:
        raise ValueError("--params-file works with one vehicle; drop it or --fleet")
    if spread is not None:
        per_vehicle: list[tuple[float, float, float] | None] = list(
            spread_starts(spread, count, base.seed)
        )
    elif len(starts) == count:
        per_vehicle = list(starts)
    else:
        per_vehicle = [starts[0] if starts else base.start] * count
    configs = []
    for k in range(count):
        north_m, east_m = home_offset_m(k)
        configs.append(
            replace(
                base,
                sysid=base.sysid + k,
                home=offset_home(base.home, north_m, east_m),
                start=per_vehicle[k],
                seed=base.seed + 7919 * k,  # own loss draws per vehicle
                stream=base.stream or "light",  # a fleet on 14540 streams onboard only if asked
            )
        )
    return configs


class FleetSimulator:
    """Many `Simulator`s, one thread, one selector. Same surface as `Simulator`."""

    def __init__(self, configs: Sequence[SimConfig], log: Callable[[str], None] | None = None):
        if not configs:
            raise ValueError("a fleet needs at least one vehicle")
        self._out = log or configs[0].log or _print_line
        self.vehicles: list[Simulator] = []
        for cfg in configs:
            self.vehicles.append(Simulator(replace(cfg, log=self._prefixed(f"@{cfg.sysid} "))))
        self._by_sysid = {v.cfg.sysid: v for v in self.vehicles}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _prefixed(self, prefix: str) -> Callable[[str], None]:
        def log(line: str) -> None:
            self._out(prefix + line)

        return log

    @property
    def cfg(self) -> SimConfig:
        return self.vehicles[0].cfg

    @property
    def connect_url(self) -> str:
        return self.vehicles[0].connect_url

    def startup_line(self) -> str:
        first, last = self.vehicles[0].cfg, self.vehicles[-1].cfg
        dests = ", ".join(f"127.0.0.1:{p}" for p in first.gcs_ports)
        return (
            f"rtlctl sim: fleet of {len(self.vehicles)} {self.vehicles[0].persona.label} "
            f"{first.vehicle} "
            f"sysids {first.sysid}-{last.sysid} sending to {dests} -- control lines '@ID "
            f"COMMAND' -- connect with --connect {self.connect_url}"
        )

    def log(self, line: str) -> None:
        self._out(line)

    def start(self) -> FleetSimulator:
        if self._thread is not None:
            return self
        for sim in self.vehicles:
            sim.open()
        self.log(self.startup_line())
        for sim in self.vehicles:
            sim.log(f"mode {sim.ap.mode_name}")
        self._thread = threading.Thread(target=self._run, name="rtlctl-sim-fleet", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        for sim in self.vehicles:
            sim.close()

    def __enter__(self) -> FleetSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        for sim in self.vehicles:
            sim.register(sel)
        try:
            while not self._stop.is_set():
                # A crashed vehicle (ArduPilot persona) only drains its sockets: its schedule
                # no longer advances, so it must not set the pace. A vehicle's wake-up changes
                # only when it is serviced: asked once per pass.
                wakes = [None if sim.crashed is not None else sim.next_wakeup()
                         for sim in self.vehicles]
                wake = min((w for w in wakes if w is not None), default=time.monotonic() + 0.2)
                events = sel.select(max(0.0, min(wake - time.monotonic(), 0.05)))
                readable: dict[int, list[int]] = {}
                for key, _mask in events:
                    sim, idx = key.data
                    readable.setdefault(id(sim), []).append(int(idx))
                now = time.monotonic()
                for sim, sim_wake in zip(self.vehicles, wakes, strict=True):
                    due = sim_wake is not None and sim_wake <= now
                    if id(sim) in readable or due:
                        sim.service(readable.get(id(sim), []))
        except Exception as exc:  # keep one line, never a silent dead fleet
            self.log(f"error: fleet loop crashed: {exc!r}")
            raise
        finally:
            sel.close()

    # -- control channel -------------------------------------------------------------------
    def vehicle(self, sysid: int) -> Simulator | None:
        return self._by_sysid.get(sysid)

    def control(self, line: str) -> str:
        """`@ID LINE`, `@* LINE`, or LINE for the first vehicle (see the module docstring)."""
        text = line.strip()
        if not text.startswith("@"):
            return self.vehicles[0].control(text)
        target, _sep, rest = text[1:].partition(" ")
        if target == "*":
            replies = {str(sim.cfg.sysid): sim.control(rest) for sim in self.vehicles}
            if all(r.startswith("{") for r in replies.values()):
                return "{" + ",".join(f'"{k}":{r}' for k, r in replies.items()) + "}"
            return json.dumps(replies, separators=(",", ":"))
        try:
            sim = self._by_sysid.get(int(target))
        except ValueError:
            sim = None
        if sim is None:
            ids = f"{self.vehicles[0].cfg.sysid}..{self.vehicles[-1].cfg.sysid}"
            return (
                f"error no vehicle {target!r}: control lines are '@ID COMMAND' with ID in "
                f"{ids} or *"
            )
        return sim.control(rest)
