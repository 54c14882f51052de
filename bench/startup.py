"""Start-up time: `rtlctl --help` (and offline commands) against a bare typer app's `--help`.

Whole processes, alternating runs, median of each; the ratio is what counts (load on the shared
machine moves both sides). Target: `rtlctl --help` ≤ 1.5× the bare typer app.

    python bench/startup.py [--runs 15]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BARE_APP = '''
import typer

app = typer.Typer(add_completion=False)


@app.command()
def hello(name: str = "world") -> None:
    """Say hello."""
    typer.echo(f"hello {name}")


@app.command()
def bye() -> None:
    """Say bye."""


app()
'''

CASES: dict[str, list[str]] = {
    "rtlctl --help": ["-m", "rtlctl", "--help"],
    "rtlctl set-params --help": ["-m", "rtlctl", "set-params", "--help"],
    "rtlctl plan --from 150,0,20": ["-m", "rtlctl", "plan", "--from", "150,0,20"],
}


def _time(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], cwd=ROOT, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bare = Path(tmp) / "bare_typer.py"
        bare.write_text(BARE_APP)
        argvs = {"bare typer --help": [str(bare), "--help"], **CASES}
        for argv in argvs.values():  # warm the page cache and .pyc files
            _time(argv)
        samples: dict[str, list[float]] = {name: [] for name in argvs}
        for _ in range(args.runs):
            for name, argv in argvs.items():  # alternate: every round runs each once
                samples[name].append(_time(argv))
    base = statistics.median(samples["bare typer --help"])
    for name, values in samples.items():
        med = statistics.median(values)
        print(f"{name:32s} median {med * 1000:6.0f} ms   ratio {med / base:4.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
