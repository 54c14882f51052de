"""Issue 9 §2 acceptance: generated bad input never gets a traceback or writes anything.

Hypothesis feeds generated profiles (rtlctl YAML, QGC .params, MAVProxy), checklists, --connect
URLs and numeric options to the real commands — in-process through `main()` with typer's
CliRunner isolation (about a millisecond a case), plus a subprocess sample — and asserts: the
exit code is one the README documents, stderr is one `rtlctl:` line without "Traceback", and,
for the runs against the simulated vehicle, its log shows no command and no parameter write.
Poisoned inputs end with an entry that is invalid whatever came before, so they must stop at
validation (exit 2) before connecting; the rest (plan --from, offline) may also succeed.

Counts (cases, tracebacks, writes on invalid input) are summed over the session and printed at
its end (tests/conftest.py). RTLCTL_FUZZ_SCALE=N multiplies every example count (bench/fuzz.py).
"""

from __future__ import annotations

import json
import os
import re
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from rtlctl.base.errors import UsageError
from rtlctl.vehicle.urls import validate_connection_url
from tests.cli_inproc import COMMAND_LOG, DOCUMENTED_EXIT_CODES, Run, run_inproc, run_subprocess
from tests.conftest import SimProcess, start_sim
from tests.fuzz_strategies import (
    PATH_ODDITIES,
    PROFILE_SUFFIX,
    checklist,
    connect_url,
    numbers,
    profile,
    rally_plan,
    rally_yaml,
)

SCALE = float(os.environ.get("RTLCTL_FUZZ_SCALE", "1"))
COUNTS: Counter[str] = Counter()
FORMATS = ("yaml", "qgc", "mavproxy")
BAD_URL = "udpin://127.0.0.1:²"  # rejected before any socket is opened


def fuzz(n: int) -> settings:
    return settings(
        max_examples=max(1, int(n * SCALE)),
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                               HealthCheck.filter_too_much],
    )


# ---------------------------------------------------------------- fixtures and checks


@pytest.fixture(scope="module")
def hover() -> Iterator[SimProcess]:
    sim = start_sim(start=(150.0, 0.0, 20.0), speedup=1.0)
    try:
        sim.wait_for(r"^mode AUTO\.LOITER", 60)
        yield sim
    finally:
        sim.stop()


@pytest.fixture(scope="module", autouse=True)
def _counts() -> Iterator[None]:
    yield
    _save_counts()


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fuzz")
    (d / "folder.csv").mkdir()
    (d / "good.yaml").write_text("params:\n  RTL_RETURN_ALT: 40\n")
    (d / "bad.yaml").write_text("params:\n  RTL_RETURN_ALT: 40m\n")
    return d


def _save_counts() -> None:
    folder = os.environ.get("RTLCTL_FUZZ_COUNTS_DIR")
    if folder and COUNTS:
        path = Path(folder) / f"{os.getpid()}.json"
        path.write_text(json.dumps(dict(COUNTS)))


def _judge(kind: str, run: Run, allowed: frozenset[int] | set[int]) -> None:
    """The property every case must have; counted before asserting so the summary is true."""
    COUNTS["cases"] += 1
    COUNTS[f"cases.{kind}"] += 1
    if run.traceback is not None or "Traceback" in run.stderr:
        COUNTS["tracebacks"] += 1
    assert run.traceback is None, run.traceback
    assert "Traceback" not in run.stderr, run.stderr
    assert run.code in DOCUMENTED_EXIT_CODES, run
    assert run.code in allowed, run
    if run.code != 0:
        assert run.is_one_line_error(), run


def _no_writes(sim: SimProcess, mark: int) -> None:
    sent = [line for line in sim.log_lines()[mark:] if re.match(COMMAND_LOG, line)]
    writes = [line for line in sent if line.startswith("param_set")]
    COUNTS["writes_on_invalid"] += len(writes)
    assert sent == [], sent


def _against(sim: SimProcess, kind: str, args: list[str], allowed: set[int] | None = None) -> Run:
    mark = sim.mark()
    run = run_inproc([*args, "--connect", sim.connect_url])
    _judge(kind, run, allowed or {2})
    _no_writes(sim, mark)
    return run


# ---------------------------------------------------------------- profiles


@pytest.mark.parametrize("fmt", FORMATS)
def test_poisoned_profiles_write_nothing(fmt: str, hover: SimProcess, work: Path) -> None:
    path = work / f"p{PROFILE_SUFFIX[fmt]}"

    @fuzz(300)
    @given(text=profile(fmt, poison=True), dry=st.booleans())
    def case(text: str, dry: bool) -> None:
        path.write_text(text, encoding="utf-8")
        _against(hover, f"set-params.{fmt}", ["set-params", str(path), "--yes",
                                              *(["--dry-run"] if dry else [])])

    case()


@pytest.mark.parametrize("fmt", FORMATS)
def test_any_profile_plans_offline_or_says_why(fmt: str, work: Path) -> None:
    path = work / f"q{PROFILE_SUFFIX[fmt]}"

    @fuzz(150)
    @given(text=profile(fmt, poison=False))
    def case(text: str) -> None:
        path.write_text(text, encoding="utf-8")
        _judge(f"plan.{fmt}", run_inproc(["plan", "--from", "150,0,20", "--profile", str(path)]),
               {0, 2})

    case()


def test_poisoned_profiles_diff_nothing(hover: SimProcess, work: Path) -> None:
    path = work / "d.yaml"

    @fuzz(100)
    @given(text=profile("yaml", poison=True))
    def case(text: str) -> None:
        path.write_text(text, encoding="utf-8")
        _against(hover, "diff", ["diff", str(path)])

    case()


# ---------------------------------------------------------------- checklists


def test_poisoned_checklists_send_nothing(hover: SimProcess, work: Path) -> None:
    path = work / "c.yaml"
    profiles = (str(work / "good.yaml"), str(work / "bad.yaml"), "good.yaml", *PATH_ODDITIES)

    @fuzz(350)
    @given(text=checklist(profiles, poison=True))
    def case(text: str) -> None:
        path.write_text(text, encoding="utf-8")
        _against(hover, "check", ["check", str(path), "--yes"])

    case()


# ---------------------------------------------------------------- rally files


@pytest.mark.parametrize("kind", ["yaml", "plan"])
def test_poisoned_rally_files_send_nothing(kind: str, hover: SimProcess, work: Path) -> None:
    path = work / f"r.{kind}"
    strategy = rally_yaml(poison=True) if kind == "yaml" else rally_plan(poison=True)

    @fuzz(150)
    @given(text=strategy, dry=st.booleans())
    def case(text: str, dry: bool) -> None:
        path.write_text(text, encoding="utf-8")
        _against(hover, f"rally.{kind}", ["rally", "set", str(path), "--yes",
                                          *(["--dry-run"] if dry else [])])

    case()


# ---------------------------------------------------------------- URLs


@fuzz(350)
@given(url=connect_url(), via_env=st.booleans())
@example(url="serial:///127.0.0.1 0", via_env=False)  # once accepted: whitespace reached MAVSDK
def test_urls_are_accepted_or_refused_in_one_line(url: str, via_env: bool) -> None:
    try:
        validate_connection_url(url)
    except UsageError:
        pass
    else:  # never connect to a generated address (127.0.0.1 only): check the shape instead
        COUNTS["urls_accepted"] += 1
        assert re.fullmatch(r"[a-z_]+://\S+", url.strip()), url
        return
    if via_env and url:  # an empty variable is an unset one (click): the default URL applies
        run = run_inproc(["status"], env={"RTLCTL_CONNECT": url})
    else:
        run = run_inproc(["status", "--connect", url])
    _judge("url", run, {2})


# ---------------------------------------------------------------- numeric options


@fuzz(250)
@given(
    north=numbers(), east=numbers(), up=numbers(),
    rule=st.sampled_from((None, "seed", "px4-1.16", "1.11", "px4-2")),
    vehicle=st.sampled_from((None, "mc", "fw", "vtol", "boat")),
)
def test_plan_from_any_numbers(
    north: str, east: str, up: str, rule: str | None, vehicle: str | None
) -> None:
    args = ["plan", "--from", f"{north},{east},{up}"]
    args += ["--rule", rule] if rule else []
    args += ["--vehicle", vehicle] if vehicle else []
    _judge("plan.from", run_inproc(args), {0, 2})


@fuzz(150)
@given(
    command=st.sampled_from(("status", "get-params", "watch", "diff")),
    value=numbers(),
)
def test_timeouts_of_any_value(command: str, value: str, work: Path) -> None:
    args = [command, *([str(work / "good.yaml")] if command == "diff" else [])]
    run = run_inproc([*args, "--timeout", value, "--connect", BAD_URL])
    _judge("timeout", run, {2})


@fuzz(250)
@given(values=st.dictionaries(
    st.sampled_from(("--return-alt", "--descend-alt", "--land-delay", "--min-dist",
                     "--cone-angle", "--loiter-radius")),
    numbers(), max_size=6,
))
def test_set_params_options_of_any_value(values: dict[str, str], hover: SimProcess) -> None:
    args = ["set-params", "--yes"]
    for option, value in values.items():
        args.append(f"{option}={value}")
    args += ["--set", "NAV_ACC_RAD=nan"]  # poison, validated after the options
    _against(hover, "set-params.options", args)


@fuzz(250)
@given(
    options=st.dictionaries(
        st.sampled_from(("--speedup", "--loss", "--latency", "--seed", "--sysid", "--gcs-port",
                         "--start", "--home", "--vehicle", "--px4-version")),
        st.one_of(numbers(), st.tuples(numbers(), numbers(), numbers()).map(",".join)),
        max_size=5,
    ),
)
def test_sim_options_of_any_value(options: dict[str, str]) -> None:
    args = ["sim"]
    for option, value in options.items():
        args.append(f"{option}={value}")
    args += ["--params-file", "/dev/zero"]  # poison: refused after every option is checked
    _judge("sim", run_inproc(args), {2})


@fuzz(60)
@given(speedup=numbers())
def test_demo_speedup_of_any_value(speedup: str, work: Path) -> None:
    run = run_inproc(["demo", f"--speedup={speedup}", "--record", str(work / "folder.csv")])
    _judge("demo", run, {2})
    assert "started" not in run.stdout


@fuzz(60)
@given(timeout=numbers(), fallback=st.sampled_from(("auto", "never", "force", "sometimes")))
def test_return_options_of_any_value(
    timeout: str, fallback: str, hover: SimProcess, work: Path
) -> None:
    _against(hover, "return", ["return", "--watch", "--yes", f"--timeout={timeout}",
                               "--fallback", fallback, "--record", str(work / "folder.csv")])


# ---------------------------------------------------------------- subprocess sample


@pytest.mark.parametrize("fmt", FORMATS)
def test_subprocess_sample(fmt: str, hover: SimProcess, work: Path) -> None:
    """The same property through a real process start (stdout/stderr as a shell sees them)."""
    path = work / f"s{PROFILE_SUFFIX[fmt]}"

    @fuzz(2)
    @given(text=profile(fmt, poison=True))
    def case(text: str) -> None:
        path.write_text(text, encoding="utf-8")
        mark = hover.mark()
        run = run_subprocess(["set-params", str(path), "--yes", "--connect", hover.connect_url])
        _judge(f"subprocess.{fmt}", run, {2})
        _no_writes(hover, mark)

    case()


# ---------------------------------------------------------------- environments, channels, signals
# Issue 20: what the terminal, a pipe, a disk or a Ctrl-C does is input too. Every case is a
# real process start (only it has its own descriptors and signals).

ENVIRONMENTS: tuple[dict[str, str], ...] = (
    {},
    {"PYTHONIOENCODING": "ascii"},
    {"PYTHONIOENCODING": "latin-1"},
    {"PYTHONIOENCODING": "cp1252"},
    {"PYTHONIOENCODING": "utf-16"},
    {"LC_ALL": "C", "PYTHONUTF8": "0"},
    {"TERM": "dumb", "COLUMNS": "20"},
    {"NO_COLOR": "1", "COLUMNS": "300"},
)
CHANNELS = ("pipe", "dev-full", "stdout-closed", "dead-pipe", "stdin-closed", "stderr-closed")
OFFLINE_COMMANDS: tuple[tuple[str, ...], ...] = (
    ("plan", "--from", "150,0,20"),
    ("plan", "--from", "150,0,20", "--json"),
    ("plan", "--from", "x"),
    ("--help",),
    ("--version",),
    ("sim", "--help"),
    ("set-params", "--help"),
    ("return", "--help"),
    ("check", "no-such-checklist.yaml"),
    ("plot", "no-such.csv"),
)
_EXEC = ("import os, sys\n"
         "for fd in map(int, os.environ.pop('RTLCTL_FUZZ_CLOSE', '').split()):\n"
         "    os.close(fd)\n"
         "os.execv(sys.executable, [sys.executable, '-m', 'rtlctl', *sys.argv[1:]])\n")


def run_channel(args: list[str], env_extra: dict[str, str], channel: str) -> Run:
    """`python -m rtlctl ARGS` with its stdout/stdin/stderr as `channel` makes them."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHONIOENCODING", "LC_")) and k != "PYTHONUTF8"}
    env.update(env_extra)
    close = {"stdout-closed": "1", "stdin-closed": "0", "stderr-closed": "2"}.get(channel, "")
    env["RTLCTL_FUZZ_CLOSE"] = close
    stdout: int | IO[bytes] = subprocess.PIPE
    full: IO[bytes] | None = None
    keep: list[int] = []
    if channel == "dev-full":
        stdout = full = open("/dev/full", "wb")  # noqa: SIM115 - closed below
    elif channel == "dead-pipe":
        r, w = os.pipe()
        os.close(r)
        stdout, keep = w, [w]
    try:
        proc = subprocess.run([sys.executable, "-c", _EXEC, *args], stdout=stdout,
                              stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=env,
                              cwd=str(Path(__file__).resolve().parent.parent), timeout=120)
    finally:
        if full is not None:
            full.close()
        for fd in keep:
            os.close(fd)
    err = proc.stderr.decode("utf-8", errors="replace")
    out = (proc.stdout or b"").decode("utf-8", errors="replace")
    return Run(proc.returncode, out, err, err if "Traceback" in err else None)


def _judge_channel(kind: str, run: Run, natural: set[int], channel: str) -> None:
    """No traceback; lost output turns a success into 74; a broken pipe after the work, never."""
    COUNTS["cases"] += 1
    COUNTS[f"cases.{kind}"] += 1
    if run.traceback is not None:
        COUNTS["tracebacks"] += 1
    assert run.traceback is None, run.traceback
    assert "Exception ignored" not in run.stderr, run.stderr
    assert run.code in DOCUMENTED_EXIT_CODES, run
    if channel in ("dev-full", "stdout-closed"):
        assert run.code in ({74} | (natural - {0})), run
    else:
        assert run.code in natural, run
    if channel != "stderr-closed":
        assert len(run.stderr_lines) <= 1, run


def _natural(args: tuple[str, ...]) -> set[int]:
    return {2} if args[0] in ("check", "plot") or "x" in args else {0}


@fuzz(24)
@given(args=st.sampled_from(OFFLINE_COMMANDS), env=st.sampled_from(ENVIRONMENTS),
       channel=st.sampled_from(CHANNELS))
def test_any_environment_and_output_channel_offline(args: tuple[str, ...], env: dict[str, str],
                                                    channel: str) -> None:
    run = run_channel(list(args), env, channel)
    _judge_channel("channel.offline", run, _natural(args), channel)
    if channel == "pipe" and env.get("PYTHONIOENCODING") in ("ascii",):
        assert run.stdout.isascii(), run.stdout[:200]


@fuzz(9)
@given(args=st.sampled_from([("status",), ("get-params",),
                             ("set-params", "--return-alt", "77", "--yes"),
                             ("set-params", "--return-alt", "77", "--dry-run")]),
       env=st.sampled_from(ENVIRONMENTS), channel=st.sampled_from(CHANNELS))
def test_any_output_channel_against_the_vehicle(args: tuple[str, ...], env: dict[str, str],
                                                channel: str, hover: SimProcess) -> None:
    mark = hover.mark()
    before = hover.param("RTL_RETURN_ALT")
    run = run_channel([*args, "--connect", hover.connect_url], env, channel)
    # a pipe already broken before the change is made: refused, nothing written (74)
    natural = {74} if "--yes" in args and channel == "dead-pipe" else {0}
    _judge_channel("channel.vehicle", run, natural, channel)
    if "--yes" in args and run.code == 74:
        assert "nothing was written" in run.stderr, run
        assert hover.param("RTL_RETURN_ALT") == before
        writes = [ln for ln in hover.log_lines()[mark:] if ln.startswith("param_set")]
        COUNTS["writes_on_invalid"] += len(writes)
        assert writes == [], writes
    elif "--yes" in args and run.code == 0:
        hover.send(f"param RTL_RETURN_ALT {before:g}")  # put it back for the next case


_AT_IMPORT = (
    "import os, runpy, signal, sys\n"
    "n, signum = int(sys.argv.pop(1)), int(sys.argv.pop(1))\n"
    "seen = [0]\n"
    "def hook(event, args):\n"
    "    if event == 'import' and (seen[0] or args[0] == 'rtlctl.cli'):\n"
    "        seen[0] += 1\n"
    "        if seen[0] == n:\n"
    "            os.kill(os.getpid(), signum)\n"
    "sys.addaudithook(hook)\n"
    "sys.argv[0] = 'rtlctl'\n"
    "runpy.run_module('rtlctl', run_name='__main__', alter_sys=True)\n"
)


_STOP_SIGNALS = {2: (130, "interrupted"), 15: (143, "SIGTERM"), 1: (129, "SIGHUP")}


@fuzz(16)
@given(args=st.sampled_from(OFFLINE_COMMANDS), nth=st.integers(1, 700),
       signum=st.sampled_from(sorted(_STOP_SIGNALS)))
def test_ctrl_c_at_any_import_is_one_line(args: tuple[str, ...], nth: int, signum: int) -> None:
    """SIGINT, SIGTERM or SIGHUP at any import: one line naming it and its own exit code."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", _AT_IMPORT, str(nth), str(signum), *args],
                          capture_output=True, text=True, timeout=120,
                          cwd=str(Path(__file__).resolve().parent.parent))
    run = Run(proc.returncode, proc.stdout, proc.stderr,
              proc.stderr if "Traceback" in proc.stderr else None)
    COUNTS["cases"] += 1
    COUNTS["cases.signal.import"] += 1
    if run.traceback is not None:
        COUNTS["tracebacks"] += 1
    assert run.traceback is None, run.traceback
    code, word = _STOP_SIGNALS[signum]
    COUNTS[f"cases.signal.import.{signum}"] += 1
    assert run.code in _natural(args) | {code}, run
    if run.code == code:
        assert run.is_one_line_error() and word in run.stderr, run
