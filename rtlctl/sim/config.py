"""What a simulated vehicle is asked to be: the options of `rtlctl sim`, as plain data."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from rtlctl.base.inputs import decimal
from rtlctl.core.returnlogic import (
    Airframe,
    Rule,
    parse_release,
    rule_for_release,
    version_for_release,
)

if TYPE_CHECKING:
    from rtlctl.sim.terrain import SimGround

VEHICLES = ("mc", "fw", "vtol")
VTOL_MODES = ("mc", "fw")
AUTOPILOTS = ("px4", "ardupilot")
ARDUCOPTER_RELEASE = (4, 6, 3)
PX4_VERSIONS = ("1.11", "1.13", "1.15", "1.16", "1.18")  # 1.18: PX4 main (px4-reference §10)
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
DEFAULT_GCS_PORT = 14540
MAX_START_M = 100_000.0  # 100 km from home
MAX_START_UP_M = 10_000.0

# Patch release reported in AUTOPILOT_VERSION for each emulated minor release.
_PATCH = {"1.11": 3, "1.13": 3, "1.15": 4, "1.16": 0, "1.18": 0}


@dataclass
class SimConfig:
    vehicle: str = "mc"
    home: tuple[float, float, float] = DEFAULT_HOME  # lat, lon, alt AMSL
    start: tuple[float, float, float] | None = None  # north, east, up from home (airborne)
    vtol_mode: str = "mc"  # a VTOL started airborne flies as a multicopter ("mc") or plane ("fw")
    no_rtl: bool = False
    no_gps: bool = False
    speedup: float = 1.0
    loss: float = 0.0
    seed: int = 1
    latency_ms: float = 0.0
    gcs_ports: tuple[int, ...] = (DEFAULT_GCS_PORT,)
    sysid: int = 1
    px4_version: str = "1.16"  # PX4 only
    params_file: Path | None = None
    autopilot: str = "px4"  # "ardupilot": ArduCopter 4.6.3 (multicopter only)
    # `--terrain FILE`: the DEM is the ground (rtlctl.sim.terrain.open_ground)
    ground: SimGround | None = field(default=None, repr=False)
    # HEARTBEATs a wall second; PX4 SITL at PX4_SIM_SPEED_FACTOR N sends N (sitl/README.md)
    heartbeat_hz: float = 1.0
    # MAVLink signing key (32 bytes): sign everything sent, ignore what is not signed with it.
    signing_key: bytes | None = field(default=None, repr=False)
    # "onboard": PX4's API-link rates (~500 msg/s, px4-reference.md §10); "normal": PX4
    # SITL's GCS link's (~370 msg/s); "light": the sim's own ~44 msg/s; None: onboard on the
    # API port 14540 with one vehicle, else light
    stream: str | None = None
    # Where log lines go (one line each, no newline); default prints to stdout.
    log: Callable[[str], None] | None = field(default=None, repr=False)

    def validate(self) -> None:
        """Raise ValueError naming the bad option and what is accepted."""
        if self.vehicle not in VEHICLES:
            raise ValueError(f"--vehicle {self.vehicle!r}: expected one of {', '.join(VEHICLES)}")
        if self.vtol_mode not in VTOL_MODES:
            raise ValueError(f"--vtol-mode {self.vtol_mode!r}: expected mc or fw")
        if self.vtol_mode == "fw" and (
            self.vehicle != "vtol" or self.start is None or not self.start[2] > 0
        ):
            raise ValueError(
                "--vtol-mode fw starts a VTOL flying as a plane: give --vehicle vtol and an "
                "airborne --start N,E,UP (UP > 0), e.g. --vehicle vtol --start 400,0,40 "
                "--vtol-mode fw"
            )
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(
                f"--autopilot {self.autopilot!r}: expected one of {', '.join(AUTOPILOTS)}"
            )
        if self.autopilot == "ardupilot" and self.vehicle != "mc":
            raise ValueError(
                f"--autopilot ardupilot emulates ArduCopter: use --vehicle mc, not {self.vehicle}"
            )
        if self.autopilot == "ardupilot" and self.params_file is not None:
            raise ValueError("--params-file works with --autopilot px4 only; drop it")
        if self.px4_version not in PX4_VERSIONS:
            raise ValueError(
                f"--px4-version {self.px4_version!r}: expected one of {', '.join(PX4_VERSIONS)}"
            )
        if self.stream is not None and self.stream not in ("onboard", "normal", "light"):
            raise ValueError(f"--stream {self.stream!r}: expected onboard, normal or light")
        if not self.speedup > 0 or self.speedup > 1000:
            raise ValueError(f"--speedup {self.speedup}: expected a number in (0, 1000]")
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"--loss {self.loss}: expected a fraction in [0, 1)")
        if not 0 <= self.latency_ms <= 10_000:  # `not` form: NaN fails too
            raise ValueError(f"--latency {self.latency_ms}: expected milliseconds in [0, 10000]")
        if not 0.1 <= self.heartbeat_hz <= 50:  # `not` form: NaN fails too
            raise ValueError(f"--heartbeat-hz {self.heartbeat_hz}: expected a rate in [0.1, 50]")
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"--sysid {self.sysid}: expected 1..255")
        if not self.gcs_ports:
            raise ValueError("--gcs-port: at least one port is needed")
        for port in self.gcs_ports:
            if not 1 <= port <= 65535:
                raise ValueError(f"--gcs-port {port}: expected 1..65535")
        lat, lon, alt = self.home
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(f"--home {self.home}: latitude/longitude out of range")
        if not -500 <= alt <= 9000:
            raise ValueError(f"--home altitude {alt:g}: expected metres AMSL in [-500, 9000]")
        if self.start is not None:
            north, east, up = self.start
            if not (abs(north) <= MAX_START_M and abs(east) <= MAX_START_M):
                raise ValueError(
                    f"--start {north:g},{east:g}: north and east must be within "
                    f"±{MAX_START_M:g} m of home"
                )
            if not 0 <= up <= MAX_START_UP_M:
                raise ValueError(f"--start up {up:g}: expected metres in [0, {MAX_START_UP_M:g}]")

    @property
    def airframe(self) -> Airframe:
        return Airframe(self.vehicle)

    @property
    def rule(self) -> Rule:
        if self.autopilot == "ardupilot":
            return Rule.ARDUCOPTER_4_6
        major, minor = parse_release(self.px4_version)
        return rule_for_release(major, minor)

    @property
    def release(self) -> tuple[int, int, int]:
        if self.autopilot == "ardupilot":
            return ARDUCOPTER_RELEASE
        major, minor = parse_release(self.px4_version)
        return major, minor, _PATCH.get(self.px4_version, 0)

    @property
    def stores_rally_relative_flag(self) -> bool:
        """PX4 after the route cache (1.18): a frame-3 rally upload reads back as frame 6, a
        frame-0 one as frame 5 (px4-reference.md §10)."""
        return self.autopilot == "px4" and parse_release(self.px4_version) > (1, 16)

    @property
    def flight_sw_version(self) -> int:
        return version_for_release(*self.release)


def parse_triple(text: str, what: str) -> tuple[float, float, float]:
    """'47.39,8.54,488' → finite floats; ValueError naming the option and the expected form."""
    parts = [decimal(p) for p in text.split(",")]
    if len(parts) != 3 or any(p is None or not math.isfinite(p) for p in parts):
        raise ValueError(f"{what} {text!r}: expected three comma-separated numbers, each finite")
    a, b, c = (float(p) for p in parts if p is not None)
    return a, b, c
