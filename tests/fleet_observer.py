"""An independent observer for fleet flights: pymavlink on a second GCS port of `rtlctl sim`.

It only listens (never sends), keeps every vehicle's latest GLOBAL_POSITION_INT and, on every
new position, the 3-D distance to each other vehicle: the minimum over the whole flight, and
the minimum among pairs closer than `near_m` horizontally. Positions on the plane tangent at
the first one heard (the fleet spans a few hundred metres).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

from pymavlink import mavutil

EARTH_RADIUS_M = 6_371_000.0


@dataclass
class Closest:
    distance_m: float = math.inf
    pair: tuple[int, int] = (0, 0)
    horizontal_m: float = math.inf
    alts_m: tuple[float, float] = (0.0, 0.0)


@dataclass
class FleetObserver:
    port: int = 0
    near_m: float = 10.0
    closest: Closest = field(default_factory=Closest)
    closest_near: Closest = field(default_factory=Closest)  # among pairs within near_m
    closest_air: Closest = field(default_factory=Closest)  # both more than 1 m above home
    samples: int = 0

    def __post_init__(self) -> None:
        self._origin: tuple[float, float] | None = None
        self._latest: dict[int, tuple[float, float, float, float]] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        # port 0: the system picks a free one (no race with other test workers for it)
        self._conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=250)
        self.port = int(self._conn.port.getsockname()[1])
        # Claimed like every test port (tests/conftest.py): the fleet may still send to it for
        # a moment after the observer closes, and another test must not be handed it then.
        from tests.ports import claim_port

        claim_port(self.port)
        self._thread = threading.Thread(target=self._run, daemon=True, name="fleet-observer")

    def start(self) -> FleetObserver:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self._conn.close()

    def reset(self) -> None:
        with self._lock:
            self.closest, self.closest_near, self.samples = Closest(), Closest(), 0
            self.closest_air = Closest()

    def heard(self) -> set[int]:
        with self._lock:
            return set(self._latest)

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.2)
            if msg is None:
                continue
            self._add(msg.get_srcSystem(), msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0,
                      msg.relative_alt / 1000.0)

    def _add(self, sysid: int, lat: float, lon: float, alt: float, up: float) -> None:
        if self._origin is None:
            self._origin = (lat, lon)
        lat0, lon0 = self._origin
        north = math.radians(lat - lat0) * EARTH_RADIUS_M
        east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
        with self._lock:
            self._latest[sysid] = (north, east, alt, up)
            self.samples += 1
            for other, (n, e, a, u) in self._latest.items():
                if other == sysid:
                    continue
                horizontal = math.hypot(n - north, e - east)
                d = math.hypot(horizontal, a - alt)
                pair = (min(sysid, other), max(sysid, other))
                if d < self.closest.distance_m:
                    self.closest = Closest(d, pair, horizontal, (alt, a))
                if horizontal < self.near_m and d < self.closest_near.distance_m:
                    self.closest_near = Closest(d, pair, horizontal, (alt, a))
                if min(up, u) > 1.0 and d < self.closest_air.distance_m:
                    self.closest_air = Closest(d, pair, horizontal, (alt, a))
