"""`--record FILE`: every telemetry sample of a watched return, one line each, flushed as written.

Flushed per line so that a crash, a Ctrl-C or a dead laptop battery loses at most the sample being
written. The columns shared with PX4's recorded flights (tests/data: t_s, mode, armed,
alt_rel_m, north_m, east_m, ground_speed_m_s, vz_down_m_s) have the same names and meaning, so
`rtlctl plot` reads either. The planned return altitude rides on every row: a recording is then
self-contained for drawing the plan over the flight.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from rtlctl.base.errors import UsageError
from rtlctl.base.outpaths import ensure_writable, open_stream
from rtlctl.base.snapshot import GeoPoint
from rtlctl.core.monitor import MonitorState
from rtlctl.core.returnlogic import ned_from

COLUMNS: tuple[str, ...] = (
    "t_s",
    "lat_deg",
    "lon_deg",
    "alt_amsl_m",
    "alt_rel_m",
    "north_m",
    "east_m",
    "distance_m",
    "ground_speed_m_s",
    "vz_down_m_s",
    "mode",
    "phase",
    "armed",
    "landed_state",
    "vtol_state",
    "target_alt_m",
    "planned_return_alt_m",
    "battery_percent",
    "gps_fix_type",
    "satellites",
    "heartbeat_age_s",
    "link_loss_percent",
    "link_lost",
    "fallback",
)

CSV_SUFFIXES = (".csv",)
JSONL_SUFFIXES = (".jsonl", ".ndjson", ".json")


def _r(value: float | None, digits: int) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(value, digits)


def sample(
    state: MonitorState,
    home: GeoPoint,
    planned_return_alt_m: float,
    dest_up_m: float = 0.0,
    *,
    elsewhere: bool = False,
) -> dict[str, Any]:
    """One recorded row from a monitor state (pure). Every column is relative to `home`, as in
    shared/flights, also when the return goes `elsewhere` (a rally point `dest_up_m` above home:
    the monitor measures against that destination, the recording does not)."""
    snap = state.snapshot
    pos = snap.position
    north = east = None
    distance = state.distance_m
    if pos is not None:
        north, east = ned_from(home.lat_deg, home.lon_deg, pos.lat_deg, pos.lon_deg)
        if elsewhere or distance is None:
            distance = math.hypot(north, east)
    vel = snap.velocity_ned_m_s
    return {
        "t_s": round(state.elapsed_s, 3),
        "lat_deg": None if pos is None else round(pos.lat_deg, 8),
        "lon_deg": None if pos is None else round(pos.lon_deg, 8),
        "alt_amsl_m": None if pos is None else _r(pos.alt_amsl_m, 2),
        "alt_rel_m": _r(snap.alt_rel_m, 2),
        "north_m": _r(north, 2),
        "east_m": _r(east, 2),
        "distance_m": _r(distance, 2),
        "ground_speed_m_s": _r(state.ground_speed_m_s, 2),
        "vz_down_m_s": None if vel is None else _r(vel[2], 2),
        "mode": snap.flight_mode.value,
        "phase": state.phase.value,
        "armed": int(snap.armed),
        "landed_state": snap.landed_state.value,
        "vtol_state": snap.vtol_state.value,
        "target_alt_m": _r(state.target_alt_m + dest_up_m, 2),
        "planned_return_alt_m": _r(planned_return_alt_m, 2),
        "battery_percent": _r(snap.battery_percent, 1),
        "gps_fix_type": snap.gps_fix_type,
        "satellites": snap.satellites,
        "heartbeat_age_s": _r(state.link_age_s, 2),
        "link_loss_percent": _r(snap.link_loss_percent, 1),
        "link_lost": int(state.link_lost),
        "fallback": int(state.fallback),
    }


def check_path(path: Path) -> None:
    """Refuse an unusable --record path before anything is sent to the vehicle (exit 2)."""
    suffix = path.suffix.lower()
    if suffix not in CSV_SUFFIXES + JSONL_SUFFIXES:
        raise UsageError(
            f"--record {path}: unknown format {suffix or '(no extension)'!r}; name the file "
            "*.csv for CSV or *.jsonl for JSON lines"
        )
    ensure_writable(path, "--record", "flight.csv")


class Recorder:
    """Writes samples as CSV (header first) or JSON lines, chosen by the file's extension.

    Streamed into the file under its own name, not temp + rename as every other output: the
    record is the flight's evidence and must be there, up to the last flushed line, if rtlctl
    crashes or is killed mid-flight — a temporary file would leave the flight hidden under a
    dot-name and the old file (or none) in its place — and it can be followed while it grows.
    It follows the same creation rules (base/outpaths.open_stream): mode from the umask, an
    existing file keeps its mode, a symlink is written through to its target.
    """

    def __init__(self, path: Path) -> None:
        check_path(path)
        self.path = path
        self._csv = path.suffix.lower() in CSV_SUFFIXES
        self._file: TextIO = open_stream(path, what="--record")
        self._writer: Any = None
        self.rows = 0
        # Why recording stopped early (a full disk, the file removed), once it has: the watch
        # goes on without it, and the exit code says the record is incomplete.
        self.stopped: str | None = None
        if self._csv:
            self._writer = csv.writer(self._file)
            self._guarded(lambda: self._writer.writerow(COLUMNS))

    def write(self, row: dict[str, Any]) -> None:
        if self.stopped is not None:
            return
        if self._writer is not None:
            get = row.get
            values = ["" if (v := get(k)) is None else v for k in COLUMNS]
            if self._guarded(lambda: self._writer.writerow(values)):
                self.rows += 1
        elif self._guarded(lambda: self._file.write(json.dumps(row, allow_nan=False) + "\n")):
            self.rows += 1

    def _guarded(self, put: Callable[[], object]) -> bool:
        """Write and flush one line; on failure remember why and stop recording."""
        try:
            put()
            self._file.flush()
            removed = os.fstat(self._file.fileno()).st_nlink == 0
        except OSError as exc:
            self._stop(f"cannot write it ({exc.strerror or exc})")
            return False
        if removed:
            self._stop("the file was removed")
            return False
        return True

    def _stop(self, reason: str) -> None:
        self.stopped = reason
        with contextlib.suppress(OSError):
            self._file.close()

    def close(self) -> None:
        if not self._file.closed:
            with contextlib.suppress(OSError, ValueError):
                if self.stopped is None and os.fstat(self._file.fileno()).st_nlink == 0:
                    self.stopped = "the file was removed"  # after its last row
            try:
                self._file.close()
            except OSError as exc:  # the last buffered line could not go out
                self.stopped = self.stopped or f"cannot write it ({exc.strerror or exc})"

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
