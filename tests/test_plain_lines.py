"""Issue 9 §5: without a terminal, each phase is announced once ("[1.0 s] phase CLIMB" printed
twice on a plane was the report), and the chain of announced phases has no gap or repeat."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import SimFactory, SimProcess

REPO = Path(__file__).resolve().parent.parent
PHASE_LINE = re.compile(r"^\[\s*[\d.]+ s\]\s+(?:FALLBACK\s+)?phase (?:(\w+) → )?(\w+)\s")


def phase_chain(stdout: str) -> list[tuple[str | None, str]]:
    return [(m.group(1), m.group(2)) for line in stdout.splitlines()
            if (m := PHASE_LINE.match(line))]


def assert_each_phase_once(chain: list[tuple[str | None, str]]) -> None:
    assert chain, "no phase line at all"
    assert chain[0][0] is None  # the first names where the return starts
    assert all(prev is not None for prev, _ in chain[1:]), chain  # then only changes
    for (_, before), (prev, now) in itertools.pairwise(chain):
        assert prev == before and now != before, chain


def test_the_chain_check_catches_a_repeated_first_phase() -> None:
    doubled = "[    1.0 s]  phase CLIMB  mode RETURN\n[    1.0 s]  phase CLIMB  mode RETURN\n"
    with pytest.raises(AssertionError):
        assert_each_phase_once(phase_chain(doubled))


@pytest.mark.flight
@pytest.mark.parametrize("vehicle", ["fw"])  # the reported case; CI budget
def test_a_return_piped_announces_each_phase_once(
    vehicle: str, sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim: SimProcess = sim_factory(vehicle=vehicle, start=(250.0, 0.0, 40.0), speedup=8.0)
    proc = subprocess.run(
        [sys.executable, "-m", "rtlctl", "return", "--watch", "--yes", "--connect",
         sim.connect_url],
        cwd=REPO, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=150,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr
    chain = phase_chain(proc.stdout)
    assert_each_phase_once(chain)
    assert chain[-1][1] in ("CIRCLING", "LANDED")
