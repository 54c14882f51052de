"""`rtlctl plot`: a recorded return drawn against its plan (altitude/distance and ground track).

Reads the recordings `--record` writes (CSV or JSON lines, rtlctl/ui/record.py) and PX4's recorded
flights (tests/data), which share the column names. The plan drawn over the flight is the
recording's own (`planned_return_alt_m`, `target_alt_m`) unless a profile or rule is given, in
which case returnlogic plans it afresh from where the return started. matplotlib is an optional
extra, imported only here and only when drawing.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import as_number, loads_json, read_text_file
from rtlctl.base.outpaths import write_atomically

RETURN_MODES = {"RETURN", "RTL", "AUTO.RTL"}
ACTIVE_PHASES = {"CLIMB", "RETURN", "TRANSITION", "DESCEND", "HOLD", "LAND", "CIRCLING"}
MISSING_MATPLOTLIB = (
    "rtlctl plot needs matplotlib, which is not installed; install it with "
    "`pip install 'rtlctl[plot]'` (or `pip install matplotlib`)"
)


@dataclass
class Recording:
    path: Path
    t_s: list[float] = field(default_factory=list)
    north_m: list[float] = field(default_factory=list)
    east_m: list[float] = field(default_factory=list)
    distance_m: list[float] = field(default_factory=list)
    alt_m: list[float] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    fallback: list[bool] = field(default_factory=list)
    planned_return_alt_m: list[float | None] = field(default_factory=list)
    target_alt_m: list[float | None] = field(default_factory=list)
    vtol_fw: list[bool] = field(default_factory=list)  # VTOL flying as a plane

    def __len__(self) -> int:
        return len(self.t_s)


def _num(value: Any) -> float | None:
    """A plottable number or None: text, huge ints (10**400) and 1e300 never reach matplotlib."""
    x = as_number(value.strip() if isinstance(value, str) else value)
    return x if x is not None and abs(x) <= _MAX_ABS else None


_MAX_ABS = 1e9  # metres or seconds; anything beyond is a corrupt row, not a flight


def _rows(path: Path, text: str) -> Iterable[tuple[int, Mapping[str, Any]]]:
    text_suffix = path.suffix.lower()
    if text_suffix in (".jsonl", ".ndjson", ".json") or text.lstrip().startswith("{"):
        for n, line in enumerate(text.splitlines(), start=1):
            if not line.strip():
                continue
            try:
                row = loads_json(line)
            except ValueError as exc:
                problem = exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc)
                raise UsageError(
                    f"{path.name} line {n}: not JSON ({problem}); give a recording "
                    "written by `rtlctl return --record`"
                ) from None
            if isinstance(row, dict):
                yield n, row
    else:
        for n, row in enumerate(csv.DictReader(io.StringIO(text, newline="")), start=2):
            # A line with more fields than the header puts them under the key None.
            yield n, {k: v for k, v in row.items() if isinstance(k, str)}


def read_recording(path: str | Path) -> Recording:
    """Samples with a position and an altitude; others (before GPS) are left out."""
    p = Path(path)
    text = read_text_file(
        p, "recording", "give a .csv or .jsonl recording written by `rtlctl return --record`"
    )
    rec = Recording(p)
    seen_columns: set[str] = set()
    try:
        for _n, row in _rows(p, text):
            seen_columns.update(row)
            alt = _num(row.get("alt_rel_m"))
            north, east = _num(row.get("north_m")), _num(row.get("east_m"))
            dist = _num(row.get("distance_m"))
            if dist is None and north is not None and east is not None:
                dist = math.hypot(north, east)
            if alt is None or dist is None:
                continue
            rec.t_s.append(_num(row.get("t_s")) or (rec.t_s[-1] if rec.t_s else 0.0))
            rec.north_m.append(north if north is not None else math.nan)
            rec.east_m.append(east if east is not None else math.nan)
            rec.distance_m.append(dist)
            rec.alt_m.append(alt)
            rec.mode.append(str(row.get("mode") or "").upper())
            rec.phase.append(str(row.get("phase") or "").upper())
            rec.fallback.append(str(row.get("fallback") or "0") not in ("0", "", "False", "false"))
            rec.planned_return_alt_m.append(_num(row.get("planned_return_alt_m")))
            rec.target_alt_m.append(_num(row.get("target_alt_m")))
            rec.vtol_fw.append(str(row.get("vtol_state") or "").upper() in ("FW", "4"))
    except UnicodeDecodeError:
        raise UsageError(f"recording {p} is not text; give a .csv or .jsonl recording") from None
    except csv.Error as exc:
        raise UsageError(f"recording {p}: not valid CSV ({exc}); give a recording") from None
    if not rec.t_s:
        need = "alt_rel_m and north_m/east_m (or distance_m)"
        have = ", ".join(sorted(seen_columns)[:8]) or "nothing"
        raise UsageError(
            f"recording {p}: no sample with {need} (columns found: {have}); give a recording "
            "written by `rtlctl return --record`"
        )
    return rec


def return_start(rec: Recording) -> int | None:
    """Index of the first sample of the return (Return mode, an active phase, or the fallback)."""
    for i in range(len(rec)):
        if rec.mode[i] in RETURN_MODES or rec.phase[i] in ACTIVE_PHASES or rec.fallback[i]:
            return i
    return None


def planned_from_recording(rec: Recording, start: int) -> list[tuple[float, float]] | None:
    """The plan the watcher recorded: climb over the start, cruise home, then each later target.

    Corners only where the recorded targets change, so it is the plan as flown-against, not a
    re-derivation of a rule.
    """
    ret = next((a for a in rec.planned_return_alt_m[start:] if a is not None), None)
    if ret is None:
        return None
    d0, h0 = rec.distance_m[start], rec.alt_m[start]
    points = [(d0, h0)]
    if h0 < ret:
        points.append((d0, ret))
    points.append((0.0, ret))
    later = [
        t
        for t, ph in zip(rec.target_alt_m[start:], rec.phase[start:], strict=True)
        if t is not None and ph in ("DESCEND", "HOLD", "LAND", "CIRCLING", "TRANSITION")
    ]
    for t in later:
        if not math.isclose(points[-1][1], t, abs_tol=0.05):
            points.append((0.0, t))
    return points


def _save(fig: Any, out: Path) -> None:
    """Render to bytes (the format from the extension), then the one atomic writer: a plot is a
    file like any other rtlctl writes (mode from the umask, symlinks written through)."""
    image = io.BytesIO()
    try:
        fig.savefig(image, dpi=110, format=out.suffix[1:] or "png")
    except (OSError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise UsageError(f"-o {out}: cannot write the image ({why}); check the path") from None
    write_atomically(out, image.getvalue(), what="-o")


def load_matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise UsageError(MISSING_MATPLOTLIB) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw(
    rec: Recording,
    planned: list[tuple[float, float]] | None,
    out: str | Path,
    *,
    title: str | None = None,
    plan_label: str = "plan",
    loiter_radius_m: float | None = None,
) -> Path:
    """Two panels: altitude against distance from home, and the ground track (north/east)."""
    plt = load_matplotlib()
    out_path = Path(out)
    start = return_start(rec)
    i0 = start if start is not None else 0
    fig, (ax_prof, ax_track) = plt.subplots(1, 2, figsize=(12, 5))
    try:
        if i0 > 0:
            ax_prof.plot(
                rec.distance_m[: i0 + 1],
                rec.alt_m[: i0 + 1],
                color="0.7",
                lw=1,
                label="before Return",
            )
        ax_prof.plot(rec.distance_m[i0:], rec.alt_m[i0:], color="tab:blue", lw=2, label="flown")
        if planned:
            ax_prof.plot(
                [p[0] for p in planned],
                [p[1] for p in planned],
                "--",
                color="tab:orange",
                lw=2,
                label=plan_label,
            )
        ax_prof.set_xlabel("horizontal distance from home (m)")
        ax_prof.set_ylabel("altitude above home (m)")
        ax_prof.set_title("altitude against distance from home")
        ax_prof.invert_xaxis()  # home on the right: the flight reads left to right
        ax_prof.grid(True, alpha=0.3)
        ax_prof.legend(loc="best")

        north, east = rec.north_m, rec.east_m
        if any(math.isfinite(x) for x in north):
            if i0 > 0:
                ax_track.plot(east[: i0 + 1], north[: i0 + 1], color="0.7", lw=1)
            ax_track.plot(east[i0:], north[i0:], color="tab:blue", lw=2, label="flown")
            if start is not None and math.isfinite(north[i0]):
                ax_track.plot(
                    [east[i0], 0.0],
                    [north[i0], 0.0],
                    "--",
                    color="tab:orange",
                    lw=2,
                    label=f"{plan_label}: straight line home" if planned else "straight line home",
                )
                ax_track.plot(
                    [east[i0]], [north[i0]], "o", color="tab:green", label="Return started"
                )
            if loiter_radius_m:
                angles = [2 * math.pi * k / 120 for k in range(121)]
                ax_track.plot(
                    [loiter_radius_m * math.sin(a) for a in angles],
                    [loiter_radius_m * math.cos(a) for a in angles],
                    ":",
                    color="tab:orange",
                    lw=1,
                    label="loiter circle",
                )
        else:
            ax_track.text(
                0.5,
                0.5,
                "no north/east columns in the recording",
                ha="center",
                va="center",
                transform=ax_track.transAxes,
            )
        ax_track.plot([0.0], [0.0], "*", color="tab:red", ms=14, label="home")
        ax_track.set_xlabel("east (m)")
        ax_track.set_ylabel("north (m)")
        ax_track.set_title("ground track")
        ax_track.set_aspect("equal", adjustable="datalim")
        ax_track.grid(True, alpha=0.3)
        # Below the panel: inside, it hides the track where the return starts (PX4 flights).
        ax_track.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize="small")
        fig.suptitle(title or rec.path.name)
        fig.tight_layout()
        _save(fig, out_path)
    finally:
        plt.close(fig)
    return out_path
