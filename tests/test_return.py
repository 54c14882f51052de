"""`rtlctl return --watch` against `rtlctl sim` with the real MAVSDK: flights, refusals, endings.

The return-altitude matrix runs in-process (run_return with a JSON-line output) to stay fast;
exit codes, stdout and stderr are tested through the real CLI in a subprocess.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import io
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import pytest

from rtlctl.base.errors import RefusedError
from rtlctl.base.snapshot import Snapshot
from rtlctl.core.returnlogic import ReturnParams, Rule, plan_return, rule_for_release
from rtlctl.flows.returning import ReturnRequest, run_return
from rtlctl.flows.watch import LineOutput
from rtlctl.vehicle import Vehicle, connect
from tests.conftest import SimFactory, SimProcess, until_snapshot

REPO = Path(__file__).resolve().parent.parent
SENT = ("NAV_RETURN_TO_LAUNCH", "DO_SET_MODE", "NAV_TAKEOFF", "DO_REPOSITION",
        "COMPONENT_ARM_DISARM", "NAV_LAND")

pytestmark = pytest.mark.flight


def commands_sent(sim: SimProcess) -> list[str]:
    """The vehicle-moving commands the sim received (MAVSDK's own connect requests excluded)."""
    return [ln for ln in sim.log_lines() if ln.startswith("cmd ") and any(c in ln for c in SENT)]


def params_file(tmp_path: Path, **values: float) -> Path:
    path = tmp_path / "params.json"
    path.write_text(json.dumps(values))
    return path


class Cli:
    """`python -m rtlctl ...` with stdout read line by line (so a test can act mid-flight)."""

    def __init__(self, *args: str) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", COLUMNS="100")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rtlctl", *args], cwd=REPO, env=env, text=True,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def records(self) -> list[dict[str, Any]]:
        with self._cond:
            return [json.loads(ln) for ln in self.lines if ln.startswith("{")]

    def wait_record(self, pred: Callable[[dict[str, Any]], bool], timeout_s: float = 60) -> None:
        import time

        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                if any(pred(json.loads(ln)) for ln in self.lines if ln.startswith("{")):
                    return
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise AssertionError("no such record; got:\n" + "\n".join(self.lines[-20:]))
                self._cond.wait(0.2)

    def finish(self, timeout_s: float = 120) -> tuple[int, str]:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise
        self._reader.join(timeout=5)
        assert self.proc.stderr is not None
        err = self.proc.stderr.read()
        assert self.proc.stdout is not None
        self.proc.stdout.close()
        self.proc.stderr.close()
        return self.proc.returncode, err


def cli_return(sim: SimProcess, *extra: str) -> Cli:
    return Cli("return", "--watch", "--yes", "--json", "--connect", sim.connect_url, *extra)


# --------------------------------------------------------------------------- the matrix


def _expected(start: tuple[float, float, float], values: dict[str, float], rule: Rule) -> float:
    params = ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(rule))
    d = math.hypot(start[0], start[1])
    return plan_return(distance_m=d, altitude_m=start[2], params=params, rule=rule).return_alt_m


def _cruise(path: Path) -> float:
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if r["phase"] == "RETURN"]
    assert len(rows) >= 3, f"only {len(rows)} RETURN samples recorded"
    return statistics.median(float(r["alt_rel_m"]) for r in rows)


# A start where the cone decides (25 m out, 3 m up): ≤ v1.11 applies the cone beyond
# RTL_MIN_DIST, v1.12+ only inside it, hence the release's own RTL_MIN_DIST. Cone 0, 45 and 90
# then give three different return altitudes under every rule.
MATRIX = [(release, cone) for release in ("1.11", "1.13", "1.15", "1.16") for cone in (0, 45, 90)]
START = (25.0, 0.0, 3.0)


class StopAfterCruise(LineOutput):
    """Ends the test's watch once the vehicle leaves RETURN: the cruise is what is measured."""

    def __init__(self, stream: io.StringIO) -> None:
        super().__init__(as_json=True, stream=stream)
        self.done = asyncio.Event()
        self.seen_return = False

    def update(self, state: Any) -> None:
        super().update(state)
        if state.phase.value == "RETURN":
            self.seen_return = True
        elif self.seen_return or state.outcome is not None:
            self.done.set()


@pytest.mark.parametrize(("release", "cone"), MATRIX, ids=[f"px4-{r}-cone{c}" for r, c in MATRIX])
async def test_cruise_altitude_matches_the_plan(
    sim_factory: SimFactory, tmp_path: Path, release: str, cone: int
) -> None:
    values = {"RTL_RETURN_ALT": 30.0, "RTL_DESCEND_ALT": 5.0, "RTL_CONE_ANG": cone,
              "RTL_LAND_DELAY": 0.0, "RTL_MIN_DIST": 10.0 if release == "1.11" else 40.0,
              "NAV_ACC_RAD": 2.0}
    sim = sim_factory(vehicle="mc", start=START, speedup=5, px4_version=release,
                      params_file=params_file(tmp_path, **values))
    record = tmp_path / "flight.csv"
    out = io.StringIO()
    output = StopAfterCruise(out)
    req = ReturnRequest(connect_url=sim.connect_url, watch=True, yes=True, as_json=True,
                        record=record, timeout_s=15)
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        flight = asyncio.create_task(run_return(req, vehicle, output=output))
        await asyncio.wait([flight, asyncio.create_task(output.done.wait())],
                           return_when=asyncio.FIRST_COMPLETED, timeout=60)
        flight.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await flight
    records = [json.loads(ln) for ln in out.getvalue().splitlines()]
    rule = rule_for_release(*(int(x) for x in release.split(".")))
    expected = _expected(START, values, rule)
    assert records[0]["rule"] == rule.value
    assert records[0]["planned_return_alt_m"] == pytest.approx(expected, abs=0.1)
    assert abs(_cruise(record) - expected) <= 1.0
    assert all(not r.get("warnings") for r in records if r["event"] in ("phase", "status"))


def test_the_matrix_covers_three_altitudes_per_rule() -> None:
    for release in ("1.11", "1.13", "1.15", "1.16"):
        rule = rule_for_release(*(int(x) for x in release.split(".")))
        alts = {
            round(_expected(START, {"RTL_RETURN_ALT": 30.0, "RTL_DESCEND_ALT": 5.0,
                                    "RTL_CONE_ANG": cone, "NAV_ACC_RAD": 2.0,
                                    "RTL_MIN_DIST": 10.0 if release == "1.11" else 40.0}, rule), 2)
            for cone in (0, 45, 90)
        }
        assert len(alts) == 3, (release, alts)


# --------------------------------------------------------------------------- airframes (CLI)


def test_multicopter_return_lands_at_home_exit_0(sim_factory: SimFactory, tmp_path: Path) -> None:
    sim = sim_factory(vehicle="mc", start=(150, 40, 15), speedup=15)
    record = tmp_path / "flight.jsonl"
    cli = cli_return(sim, "--record", str(record))
    code, err = cli.finish()
    records = cli.records()
    assert code == 0, err
    phases = [r["phase"] for r in records if r["event"] == "phase"]
    assert phases[-1] == "LANDED" and "RETURN" in phases
    summary = records[-1]
    assert summary["event"] == "summary" and summary["exit_code"] == 0
    assert abs(summary["cruise_error_m"]) <= 1.0 and summary["landing_distance_m"] < 2.0
    assert [c.split()[1] for c in commands_sent(sim)] == ["MAV_CMD_DO_SET_MODE"]
    rows = [json.loads(ln) for ln in record.read_text().splitlines()]
    assert rows
    assert {"t_s", "lat_deg", "alt_rel_m", "mode", "phase", "heartbeat_age_s"} <= set(rows[0])


def test_plane_return_ends_circling_home_exit_0(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="fw", start=(500, 0, 100), speedup=10)
    cli = cli_return(sim)
    code, err = cli.finish()
    summary = cli.records()[-1]
    assert code == 0, err
    assert summary["final_phase"] == "CIRCLING" and "circling" in summary["result"]
    assert abs(summary["cruise_error_m"]) <= 1.0


async def test_vtol_in_fixed_wing_transitions_and_lands_exit_0(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="vtol", start=(400, 0, 40), speedup=8)
    async with connect(sim.connect_url, timeout_s=15) as vehicle:
        await vehicle.wait_for_telemetry(5)
        for _ in range(50):  # MAVSDK must first hear EXTENDED_SYS_STATE (transition support)
            try:
                await vehicle.transition_to_fixedwing()
                break
            except RefusedError:
                await asyncio.sleep(0.1)
        await until_snapshot(vehicle, lambda s: s.vtol_state.value == "FW", 30, "FW flight")
    cli = cli_return(sim)
    code, err = cli.finish()
    records = cli.records()
    phases = [r["phase"] for r in records if r["event"] == "phase"]
    assert code == 0, err
    assert "TRANSITION" in phases and phases[-1] == "LANDED"
    assert records[0]["phases"][-3:] == ["TRANSITION", "LAND", "LANDED"]


# --------------------------------------------------------------------------- endings


def test_stick_takeover_mid_return_is_exit_5(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(300, 0, 30), speedup=3)
    cli = cli_return(sim)
    cli.wait_record(lambda r: r.get("phase") == "RETURN" and r["distance_m"] < 290)
    assert sim.send("sticks").startswith("ok")
    code, err = cli.finish()
    assert code == 5, err
    assert "pilot took over" in err and "POSCTL" in err
    assert cli.records()[-1]["exit_code"] == 5


def test_five_second_link_cut_shows_link_lost_then_completes(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(250, 0, 30), speedup=5)
    cli = cli_return(sim, "--timeout", "15")
    cli.wait_record(lambda r: r.get("phase") == "RETURN")
    assert sim.send("cut-link 5").startswith("ok")
    code, err = cli.finish()
    events = [r["event"] for r in cli.records()]
    assert code == 0, err
    assert "link_lost" in events and "link_back" in events
    assert events.index("link_lost") < events.index("link_back")
    assert cli.records()[-1]["final_phase"] == "LANDED"


def test_ctrl_c_stops_watching_never_the_vehicle(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(300, 0, 30), speedup=2)
    cli = cli_return(sim)
    cli.wait_record(lambda r: r.get("phase") == "RETURN")
    before = commands_sent(sim)
    cli.proc.send_signal(signal.SIGINT)
    code, err = cli.finish()
    assert code == 130
    assert "vehicle continues" in err
    assert commands_sent(sim) == before
    state = sim.state()  # still flying PX4's Return, on its way home
    assert state["mode"] == "AUTO.RTL" and state["armed"] and not state["landed"], state
    assert state["phase"] in ("CLIMB", "RETURN"), state


# --------------------------------------------------------------------------- refusals


def _refused(sim: SimProcess, *extra: str) -> tuple[int, str, list[dict[str, Any]]]:
    cli = Cli("return", "--yes", "--json", "--connect", sim.connect_url, "--timeout", "5", *extra)
    code, err = cli.finish(60)
    return code, err, cli.records()


def test_on_the_ground_is_refused_and_nothing_is_sent(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc")
    code, err, records = _refused(sim, "--watch")
    assert code == 4
    assert "disarmed" in err and "take off first" in err and err.count("\n") == 1
    message = err.split("rtlctl: ", 1)[1].strip()
    assert records == [{"event": "error", "exit_code": 4, "message": message}]
    assert commands_sent(sim) == []


def test_without_gps_is_refused_and_nothing_is_sent(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(50, 0, 20), no_gps=True)
    code, err, _ = _refused(sim)
    assert code == 4 and "Return needs GPS and a home position" in err
    assert commands_sent(sim) == []


def test_without_home_is_refused_and_nothing_is_sent(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(50, 0, 20))
    assert sim.send("clear-home").startswith("ok")
    code, err, _ = _refused(sim)
    assert code == 4 and "Return needs GPS and a home position" in err and "home" in err
    assert commands_sent(sim) == []


def test_without_return_the_fallback_flies_and_lands(sim_factory: SimFactory) -> None:
    """--fallback auto (the default): Return refused as UNSUPPORTED → rtlctl flies it."""
    sim = sim_factory(vehicle="mc", start=(80, 0, 15), no_rtl=True, speedup=5)
    cli = cli_return(sim)
    code, err = cli.finish()
    records = cli.records()
    assert code == 0, err
    assert records[0]["fallback"] is True and "UNSUPPORTED" in records[0]["fallback_reason"]
    assert records[-1]["final_phase"] == "LANDED" and records[-1]["fallback"] is True
    assert any(r["event"] == "message" and r["text"].startswith("FALLBACK") for r in records)


def test_fallback_never_names_the_reason(sim_factory: SimFactory) -> None:
    sim = sim_factory(vehicle="mc", start=(50, 0, 20), no_rtl=True)
    code, err, _ = _refused(sim, "--fallback", "never")
    assert code == 4 and "UNSUPPORTED" in err and "--fallback auto" in err


def test_without_a_tty_yes_is_required() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "return", "--connect", "udpin://127.0.0.1:9"],
        cwd=REPO, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60,
    )
    assert result.returncode == 2
    assert "--yes" in result.stderr and result.stderr.count("\n") == 1


def test_bad_record_extension_is_a_usage_error() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "return", "--yes", "--record", "x.txt",
         "--connect", "udpin://127.0.0.1:9"],
        cwd=REPO, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60,
    )
    assert result.returncode == 2 and "*.csv" in result.stderr


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("return", "--yes", "--fallback", "bogus"), ("--fallback", "auto, never or force")),
        (("return", "--yes", "--rule", "bogus"), ("--rule", "px4-1.16")),
        (("return", "--yes", "--record", "/nonexistent-dir/x.csv"), ("does not exist", "create")),
        (("watch", "--rule", "px4-9"), ("--rule", "seed")),
        (("watch", "--record", "x.txt"), ("*.csv", "*.jsonl")),
        (("demo", "--speedup", "100"), ("--speedup", "from 1 to 50")),
    ],
    ids=["fallback", "rule", "record-folder", "watch-rule", "watch-record", "demo-speedup"],
)
def test_usage_errors_are_one_line_exit_2_and_send_nothing(
    args: tuple[str, ...], words: tuple[str, ...]
) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", *args, "--connect", "udpin://127.0.0.1:9"]
        if args[0] != "demo" else [sys.executable, "-m", "rtlctl", *args],
        cwd=REPO, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=60,
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert all(w in result.stderr for w in words), result.stderr


class _NeverEngages:
    """Acknowledges Return and stays in Hold (a broken or stripped Return)."""

    def __init__(self) -> None:
        from rtlctl.base.snapshot import FlightMode
        from tests.replay_support import snap as make_snap

        self._snap = make_snap(0.0, 50, 0, 20, mode=FlightMode.HOLD)
        self.sent = 0

    async def return_to_launch(self) -> None:
        self.sent += 1

    def snapshot(self) -> Snapshot:
        return self._snap


@pytest.mark.parametrize("choice", ["auto", "never"])
async def test_return_accepted_but_never_engaged(
    choice: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """auto: the mode never engaging hands over to the fallback; never: exit 4 naming why."""
    from rtlctl.base.errors import RefusedError
    from rtlctl.flows import returning, trigger

    monkeypatch.setattr(trigger, "ENGAGE_WAIT_S", 0.0)
    never = _NeverEngages()
    vehicle = cast(Vehicle, never)  # the fake where trigger() takes the Vehicle seam
    req = ReturnRequest(
        connect_url="udpin://127.0.0.1:9", fallback=returning.parse_fallback(choice)
    )
    if choice == "auto":
        reason = await trigger.trigger(vehicle, req)
        assert "mode stayed HOLD" in reason
    else:
        with pytest.raises(RefusedError) as err:
            await trigger.trigger(vehicle, req)
        assert int(err.value.exit_code) == 4 and "--fallback auto" in err.value.message
    assert never.sent == 1
