"""A long fuzz run: tests/test_fuzz_inputs.py with every example count multiplied.

    python bench/fuzz.py            # 20× the suite's cases (about 60 000), 2 workers
    python bench/fuzz.py --scale 5 --workers 1

Prints the session's counts line (cases by kind, tracebacks, writes on invalid input) and exits
with pytest's status: 0 only if no case broke the property.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=20.0, help="multiplier of the example counts")
    ap.add_argument("--workers", type=int, default=2, help="pytest-xdist workers (≤ 2 here)")
    args = ap.parse_args()
    env = dict(os.environ, RTLCTL_FUZZ_SCALE=f"{args.scale:g}")
    env.pop("RTLCTL_FUZZ_COUNTS_DIR", None)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
           "-o", "timeout=0", "tests/test_fuzz_inputs.py"]
    if args.workers > 1:
        cmd += ["-n", str(args.workers)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    elapsed = time.monotonic() - t0
    summary = [line for line in proc.stdout.splitlines() if line.startswith("fuzz inputs:")]
    tail = proc.stdout.strip().splitlines()[-1:] if proc.stdout.strip() else []
    for line in summary + tail:
        print(line)
    if proc.returncode != 0:
        print(proc.stdout[-6000:], proc.stderr[-2000:], sep="\n")
    print(f"scale {args.scale:g}: {elapsed:.0f} s wall")
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
