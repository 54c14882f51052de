"""`rtlctl plot`: a synthetic recording (written by rtlctl.ui.record) drawn against its plan."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from rtlctl.ui.plot import planned_from_recording, read_recording, return_start
from rtlctl.ui.record import COLUMNS, Recorder
from tests.datafiles import flight_file

REPO = Path(__file__).resolve().parent.parent
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic_rows() -> list[dict[str, Any]]:
    """Hover 150 m north at 20 m, then Return: climb to 40, fly home, descend to 15, land."""
    rows: list[dict[str, Any]] = []
    t = 0.0

    def add(north: float, up: float, mode: str, phase: str, target: float | None) -> None:
        nonlocal t
        row: dict[str, Any] = dict.fromkeys(COLUMNS)
        row.update(t_s=round(t, 2), north_m=north, east_m=0.3 * (north / 150.0),
                   distance_m=abs(north), alt_rel_m=up, mode=mode, phase=phase,
                   target_alt_m=target, planned_return_alt_m=40.0 if mode == "RETURN" else None,
                   armed=1, fallback=0, ground_speed_m_s=5.0)
        rows.append(row)
        t += 0.2

    for _ in range(10):
        add(150.0, 20.0, "HOLD", "IDLE", None)
    for k in range(20):
        add(150.0, 20.0 + k, "RETURN", "CLIMB", 40.0)
    for k in range(150):
        add(150.0 - k, 40.0, "RETURN", "RETURN", 40.0)
    for k in range(25):
        add(0.0, 40.0 - k, "RETURN", "DESCEND", 15.0)
    for _ in range(10):
        add(0.0, 15.0, "RETURN", "HOLD", 15.0)
    for k in range(16):
        add(0.0, max(0.0, 15.0 - k), "RETURN", "LAND", 0.0)
    return rows


def write_recording(path: Path) -> Path:
    with Recorder(path) as rec:
        for row in synthetic_rows():
            rec.write(row)
    return path


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_reads_what_record_writes(tmp_path: Path, suffix: str) -> None:
    rec = read_recording(write_recording(tmp_path / f"flight{suffix}"))
    assert len(rec) == len(synthetic_rows())
    start = return_start(rec)
    assert start == 10
    planned = planned_from_recording(rec, start)
    assert planned == [(150.0, 20.0), (150.0, 40.0), (0.0, 40.0), (0.0, 15.0), (0.0, 0.0)]


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_cli_writes_a_png(tmp_path: Path, suffix: str) -> None:
    src = write_recording(tmp_path / f"flight{suffix}")
    out = tmp_path / "return.png"
    proc = subprocess.run([sys.executable, "-m", "rtlctl", "plot", str(src), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {out}" in proc.stdout
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 20_000  # two panels, lines, legends


def test_fresh_plan_from_profile(tmp_path: Path) -> None:
    src = write_recording(tmp_path / "flight.csv")
    out = tmp_path / "fresh.png"
    proc = subprocess.run(
        [sys.executable, "-m", "rtlctl", "plot", str(src), "-o", str(out), "--rule", "px4-1.16",
         "--profile", str(REPO / "examples/profiles/default.yaml")],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes().startswith(PNG_MAGIC)


@pytest.mark.parametrize(("flight", "vehicle"), [("quad", "mc"), ("plane", "fw"), ("vtol", "vtol")])
def test_px4_flight_files_plot(tmp_path: Path, flight: str, vehicle: str) -> None:
    """The real PX4 flights read (every row, the return found where PX4 entered RTL) and draw
    with a fresh plan over them (they record none)."""
    path = flight_file(flight)
    rec = read_recording(path)
    with path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rec) == len(rows)
    start = return_start(rec)
    assert start is not None and rows[start]["mode"] == "RTL"
    assert start == next(i for i, r in enumerate(rows) if r["mode"] == "RTL")
    out = tmp_path / f"{flight}.png"
    proc = subprocess.run(
        [sys.executable, "-m", "rtlctl", "plot", str(path), "-o", str(out), "--rule", "px4-1.16",
         "--vehicle", vehicle],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"wrote {out}"  # no "no plan in the recording" note
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 20_000


@pytest.mark.parametrize(
    ("content", "name", "words"),
    [
        ("t_s,foo\n1,2\n", "x.csv", "no sample with alt_rel_m"),
        ('{"t_s": 1}\nnot json\n', "x.jsonl", "x.jsonl line 2: not JSON"),
    ],
)
def test_bad_recordings_exit_2(tmp_path: Path, content: str, name: str, words: str) -> None:
    path = tmp_path / name
    path.write_text(content)
    proc = subprocess.run([sys.executable, "-m", "rtlctl", "plot", str(path), "-o",
                           str(tmp_path / "o.png")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_missing_file_and_bad_output(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "rtlctl", "plot", str(tmp_path / "none.csv")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no such file" in proc.stderr
    src = write_recording(tmp_path / "f.csv")
    proc = subprocess.run([sys.executable, "-m", "rtlctl", "plot", str(src), "-o", "x.svg"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "PNG" in proc.stderr


def test_missing_matplotlib_one_line_exit_2(tmp_path: Path) -> None:
    src = write_recording(tmp_path / "f.csv")
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "from rtlctl.cli import main\n"
        f"sys.argv = ['rtlctl', 'plot', {str(src)!r}, '-o', {str(tmp_path / 'o.png')!r}]\n"
        "main()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'rtlctl[plot]'" in lines[0]
    assert not (tmp_path / "o.png").exists()


def test_unwritable_output_one_line_exit_2(tmp_path: Path) -> None:
    src = write_recording(tmp_path / "f.csv")
    targets = [(tmp_path / "none" / "o.png", "does not exist")]
    if Path("/proc/self").exists():
        targets.append((Path("/proc/o.png"), "cannot write"))  # even for root
    for target, words in targets:
        proc = subprocess.run([sys.executable, "-m", "rtlctl", "plot", str(src), "-o",
                               str(target)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in proc.stderr


def test_png_is_readable_like_any_new_file(tmp_path: Path) -> None:
    """mkstemp makes 0600 files; the image must get the mode open() would give (umask)."""
    src = write_recording(tmp_path / "f.csv")
    out = tmp_path / "o.png"
    proc = subprocess.run([sys.executable, "-m", "rtlctl", "plot", str(src), "-o", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    mask = os.umask(0)
    os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~mask
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".o.")] == []
