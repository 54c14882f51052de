"""End-to-end gaps of the fleet return: `watch --all` following a fleet Return to touchdown, and
Ctrl-C part-way through `return --all --separation M` (who holds where, what is put back).

Parameters and vehicle states are read from the sim's own control lines, not through rtlctl.
"""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import SimFactory, SimProcess, wait_until

REPO = Path(__file__).resolve().parents[1]
STARTS = ["--start", "60,0,20", "--start", "-40,30,25", "--start", "20,-50,15"]


def rtlctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL, cwd=str(REPO))


def states(sim: SimProcess) -> dict[int, dict[str, Any]]:
    return {int(k): v for k, v in json.loads(sim.send("@* state")).items()}


def params(sim: SimProcess) -> dict[int, dict[str, float]]:
    return {k: dict(s["params"]) for k, s in states(sim).items()}


def _all_ok(reply: str) -> bool:
    return all(str(r).startswith("ok") for r in json.loads(reply).values())


@pytest.mark.flight
def test_watch_all_follows_a_fleet_return_to_touchdown(
    sim_factory: SimFactory, tmp_path: Path
) -> None:
    sim = sim_factory(speedup=20, extra_args=["--fleet", "3", *STARTS])
    # The sim's clock stands still until the watch has attached: at speedup 20 the return is
    # over in a few seconds, less than a process start on a loaded machine takes, and a watch
    # that came too late waited for a Return that had already ended (issue 16 §7).
    assert _all_ok(sim.send("@* pause"))
    triggered = rtlctl("return", "--all", "--yes", "--connect", sim.connect_url)
    assert triggered.returncode == 0, triggered.stderr[-2000:]
    mark = sim.mark()
    with (tmp_path / "watch.err").open("w+") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "rtlctl", "watch", "--all", "--json", "--connect",
             sim.connect_url],
            stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, text=True,
            cwd=str(REPO),
        )
        out = _Lines(proc)
        try:
            wait_until(lambda: {r.get("sysid") for r in out.records()} >= {1, 2, 3}, 120,
                       what="the watch attached to all three")
            assert _all_ok(sim.send("@* resume"))
            code = proc.wait(timeout=180)
            out.join()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        err.seek(0)
        stderr = err.read()
    assert code == 0, stderr[-2000:]
    records = out.records()
    assert records and all("sysid" in r for r in records[:-1])
    assert all(r["attached"] for r in records if r.get("event") == "start")
    summary = records[-1]
    assert summary["event"] == "fleet_summary" and summary["exit_code"] == 0
    assert sorted(v["sysid"] for v in summary["vehicles"]) == [1, 2, 3]
    assert all(v["exit_code"] == 0 for v in summary["vehicles"]), summary
    assert {r["sysid"] for r in records[:-1]} == {1, 2, 3}
    # watch ends on touchdown; the sim's land detector disarms a few (sim) seconds later
    def all_down() -> dict[int, dict[str, Any]]:
        """Every vehicle's state once all are disarmed on the ground, else {} (wait on)."""
        f = states(sim)
        return f if all(not s["armed"] and s["landed"] for s in f.values()) else {}

    final = wait_until(all_down, 120.0, what="all three disarmed on the ground")
    assert all(not s["armed"] and s["landed"] for s in final.values()), final
    # watch sent nothing: no mode change, Land or parameter write after the trigger's own
    assert not [ln for ln in sim.log_lines()[mark:]
                if "DO_SET_MODE" in ln or "NAV_LAND" in ln or "param_set" in ln]


class _Lines:
    """A running rtlctl's stdout, read line by line on a thread (every wait has a deadline)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            with self._lock:
                self.lines.append(raw.rstrip("\n"))

    def records(self) -> list[dict[str, Any]]:
        with self._lock:
            return [json.loads(ln) for ln in self.lines if ln.startswith("{")]

    def join(self) -> None:
        self._thread.join(timeout=10)


@pytest.mark.flight
def test_ctrl_c_while_the_stack_holds_names_them_and_restores_all_but_land_delay(
    sim_factory: SimFactory,
) -> None:
    sim = sim_factory(speedup=20, extra_args=["--fleet", "3", *STARTS])
    before = params(sim)
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "return", "--all", "--separation", "5", "--yes",
         "--json", "--connect", sim.connect_url],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        cwd=str(REPO),
    )
    out = _Lines(proc)
    try:
        # every vehicle holds once the first landing starts; Ctrl-C before the others land
        wait_until(lambda: any(r.get("event") == "landing" for r in out.records())
                   or proc.poll() is not None, 180, what="the first landing")
        assert proc.poll() is None, (proc.returncode, out.lines[-20:],
                                     proc.stderr.read()[-2000:] if proc.stderr else "")
        # the clock stands still from here: the others still hold however late a loaded machine
        # delivers and handles the Ctrl-C
        assert _all_ok(sim.send("@* pause"))
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        out.join()
        assert proc.stderr is not None
        stderr = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert code == 130, stderr[-2000:]
    assert "Traceback" not in stderr
    records = out.records()
    schedule = next(r for r in records if r.get("event") == "schedule")
    changed = {s["sysid"]: set(s["changes"]) for s in schedule["slots"]}
    assert sorted(changed) == [1, 2, 3] and all("RTL_LAND_DELAY" in c for c in changed.values())
    summary = records[-1]
    assert summary["event"] == "fleet_summary" and summary["exit_code"] == 130
    # the ones not landed are named with where they hold
    stopped = {v["sysid"]: v for v in summary["vehicles"] if v["exit_code"] == 130}
    assert len(stopped) >= 2, summary
    assert all(f"sysid {s} at " in v["result"] and "m from home" in v["result"]
               for s, v in stopped.items()), summary
    restored = {r["sysid"]: r["text"] for r in records if r.get("event") == "restored"}
    assert sorted(restored) == [1, 2, 3]
    after = params(sim)
    for sysid, names in changed.items():
        kept = "keeps RTL_LAND_DELAY -1" in restored[sysid]
        for name in names:
            if name == "RTL_LAND_DELAY" and kept:
                assert after[sysid][name] == -1, (sysid, restored[sysid])
                assert f"set RTL_LAND_DELAY {before[sysid][name]:g} again" in restored[sysid]
            else:
                assert after[sysid][name] == before[sysid][name], (sysid, name)
    # every vehicle still holding keeps -1; the first one may have touched down meanwhile
    holding = [s for s in stopped if "landing" not in {
        r.get("event") for r in records if r.get("sysid") == s}]
    assert holding and all("keeps RTL_LAND_DELAY -1" in restored[s] for s in holding)
    assert all(p == before[s][n] for s, ps in after.items() for n, p in ps.items()
               if n not in changed[s])


@pytest.mark.flight
def test_fallback_vehicles_fly_the_stack_and_land_one_at_a_time(sim_factory: SimFactory) -> None:
    sim = sim_factory(speedup=20, no_rtl=True, extra_args=["--fleet", "3", *STARTS])
    before = params(sim)
    done = rtlctl("return", "--all", "--separation", "5", "--yes", "--json",
                  "--connect", sim.connect_url)
    assert done.returncode == 0, done.stderr[-2000:]
    records = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    schedule = next(r for r in records if r.get("event") == "schedule")
    order = [s["sysid"] for s in schedule["slots"]]
    # each flew the offboard fallback to its hold and was handed to Hold, not landed by it
    ends = {r["sysid"]: r for r in records if r.get("event") == "summary"}
    assert sorted(ends) == [1, 2, 3]
    assert all(e["fallback"] and e["final_phase"] == "HOLD" for e in ends.values()), ends
    stacked = sorted(ends[s]["planned_return_alt_m"] for s in order)
    assert all(b - a >= 5 - 1e-6 for a, b in itertools.pairwise(stacked))
    # then rtlctl landed them lowest first, each after the one before had landed and disarmed
    assert [r["sysid"] for r in records if r.get("event") == "landed"] == order
    lands = [int(ln.split()[0][1:]) for ln in sim.log_lines()
             if "NAV_LAND" in ln and ln.startswith("@")]
    assert list(dict.fromkeys(lands)) == order, lands
    final = states(sim)
    assert all(not s["armed"] and s["landed"] for s in final.values()), final
    assert params(sim) == before
