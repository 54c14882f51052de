"""What MAVLink signing costs: a parameter round trip and the watch loop's CPU, signed vs unsigned.

Six ways of connecting, measured in the same run against their own fresh `rtlctl sim`, each
in a child process (its own CPU only, MAVSDK's threads included, the simulator excluded), the
kinds alternating so that drift in machine load hits all of them:

- direct: MAVSDK on the link itself, no relay (rtlctl before signing; the relay bypassed);
- unsigned: rtlctl as it ships without a key: the relay listens while the vehicles are chosen
  (a signing one is named), then steps aside and MAVSDK takes the link (vehicle/fleet.py);
- relay: no key, the Python relay kept in the path (as `rtlctl return` and udpout:// keep it);
- signed: a signing sim, rtlctl with the key, as it ships: once the vehicles are chosen
  MAVSDK takes the port and the native path (vehicle/signing/native.py) signs every frame out
  and verifies every frame in inline, in MAVSDK's own socket calls;
- signed-thread: the same with the native path on a reading thread of its own handing MAVSDK's
  raw:// connection what passes (RTLCTL_SIGNING_INLINE=0): as udpout:// links and `rtlctl
  return` (which keeps the relay) are carried;
- signed-py: the same with the Python relay (RTLCTL_SIGNING_NATIVE=0): where the native path
  was not built.

Parameter round trip: RTL_RETURN_ALT set and read back (set_param waits for the PARAM_VALUE
echo), median milliseconds over --round-trips. Watch loop: bench/watch.py's `watch_loop` (the
adapter, monitor, Live dashboard, recorder) during a long Return at real time, CPU seconds per
minute of flight. Targets: signed within 1.1× unsigned (issue 19) and unsigned within 1.1×
direct (a link without a key costs what a direct one does).

The run ends with the round trip once more, signed and unsigned in ONE process, alternating,
against two sims (`paired`): the kinds then share the machine's load, the CPU the process runs
on and its caches, which separate children cannot promise — on this shared 2-core machine the
same code's medians move by ±20 % from one child to the next.

Usage: python bench/signing.py [--seconds S] [--rounds N] [--round-trips N] [--latency MS]
       python bench/signing.py --paired [--rounds N] [--round-trips N] [--latency MS]

--latency MS: the sim delays every datagram by MS each way, as a radio link does; on loopback
(the default) a round trip is under a millisecond and the relay's crossings are a large part of it.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, TypedDict

REPO = Path(__file__).resolve().parent.parent
PASSPHRASE = "bench signing passphrase"
KINDS = ("direct", "unsigned", "relay", "signed", "signed-thread", "signed-py")
SIGNED = ("signed", "signed-thread", "signed-py")

ChildResult = dict[str, Any]  # a child's last line of JSON: round trips or the watch loop's


class RoundTrips(TypedDict):
    median_ms: float
    cpu_ms: float
    times_ms: list[float]


def _watch_bench() -> Any:
    spec = importlib.util.spec_from_file_location("bench_watch", REPO / "bench" / "watch.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


async def round_trips(url: str, n: int) -> RoundTrips:
    from rtlctl.base.paramcodec import ParamType
    from rtlctl.vehicle import connect

    async with connect(url, 15) as vehicle:
        await vehicle.get_param("RTL_RETURN_ALT")
        times_ms = []
        c0 = time.process_time()
        for i in range(n):
            t0 = time.perf_counter()
            await vehicle.set_param("RTL_RETURN_ALT", 30.0 + i % 7, ParamType.FLOAT)
            value = await vehicle.get_param("RTL_RETURN_ALT")
            times_ms.append((time.perf_counter() - t0) * 1000.0)
            assert value.value == 30.0 + i % 7
        cpu = time.process_time() - c0
    return {"median_ms": statistics.median(times_ms), "cpu_ms": cpu / n * 1000.0,
            "times_ms": times_ms}


async def paired_round_trips(signed_url: str, unsigned_url: str, n: int) -> dict[str, float]:
    """Signed and unsigned round trips in one process, alternating (which goes first flips
    every time): the load of the machine, the CPU the process was placed on and its caches
    are the same for both, which separate children cannot promise."""
    from contextlib import AsyncExitStack

    from rtlctl.base import signingkey
    from rtlctl.base.paramcodec import ParamType
    from rtlctl.vehicle import connect

    async with AsyncExitStack() as stack:
        signingkey.choose_text(PASSPHRASE)  # read once, as each connection opens
        signed = await stack.enter_async_context(connect(signed_url, 15))
        signingkey.forget()
        unsigned = await stack.enter_async_context(connect(unsigned_url, 15))
        times_ms: dict[str, list[float]] = {"signed": [], "unsigned": []}
        for vehicle in (signed, unsigned):
            await vehicle.get_param("RTL_RETURN_ALT")
        for i in range(n):
            pair = (("signed", signed), ("unsigned", unsigned))
            for kind, vehicle in pair if i % 2 == 0 else pair[::-1]:
                t0 = time.perf_counter()
                await vehicle.set_param("RTL_RETURN_ALT", 30.0 + i % 7, ParamType.FLOAT)
                value = await vehicle.get_param("RTL_RETURN_ALT")
                times_ms[kind].append((time.perf_counter() - t0) * 1000.0)
                assert value.value == 30.0 + i % 7
    return {"signed_ms": statistics.median(times_ms["signed"]),
            "unsigned_ms": statistics.median(times_ms["unsigned"])}


def paired(rounds: int, n: int, tmp: Path, latency_ms: float) -> None:
    """--paired: rounds of paired_round_trips, each against two fresh sims."""
    watch = _watch_bench()
    key_file = tmp / "key"
    key_file.write_text(PASSPHRASE)
    key_file.chmod(0o600)
    ratios, signed_ms, unsigned_ms = [], [], []
    for r in range(rounds):
        ports = watch.free_port(), watch.free_port()
        sims = []
        for port, extra in zip(ports, (["--signing-key-file", str(key_file)], []), strict=True):
            args = ["--vehicle", "mc", "--gcs-port", str(port), *extra]
            if latency_ms:
                args += ["--latency", f"{latency_ms:g}"]
            sims.append(subprocess.Popen([sys.executable, "-m", "rtlctl", "sim", *args],
                                         cwd=REPO, stdin=subprocess.PIPE,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        try:
            out = subprocess.run(
                [sys.executable, __file__, "--child", "paired", "params",
                 f"udpin://127.0.0.1:{ports[0]}", "--unsigned-url",
                 f"udpin://127.0.0.1:{ports[1]}", "--round-trips", str(n)],
                cwd=REPO, capture_output=True, text=True, timeout=300,
                env={**os.environ, "PYTHONPATH": str(REPO), "XDG_STATE_HOME": str(tmp / "state")},
            )
            if out.returncode != 0:
                raise SystemExit(f"paired child failed:\n{out.stderr[-2000:]}")
            result = json.loads(out.stdout.strip().splitlines()[-1])
        finally:
            for sim in sims:
                sim.terminate()
                sim.wait(timeout=10)
        signed_ms.append(result["signed_ms"])
        unsigned_ms.append(result["unsigned_ms"])
        ratios.append(result["signed_ms"] / result["unsigned_ms"])
        print(f"round {r + 1}: signed {signed_ms[-1]:.3f} ms, unsigned {unsigned_ms[-1]:.3f} ms "
              f"(median of {n} each), ratio {ratios[-1]:.2f}×", flush=True)
    print(f"\npaired, one process: param round trip signed {statistics.median(signed_ms):.3f} ms"
          f" vs unsigned {statistics.median(unsigned_ms):.3f} ms: signed / unsigned "
          f"{statistics.median(ratios):.2f}× (median of {rounds} rounds' ratios; target ≤ 1.1×)")


def child(kind: str, test: str, url: str, seconds: float, n: int,
          unsigned_url: str | None = None) -> None:
    if kind == "paired":
        from rtlctl.cli.runner import run_async

        assert unsigned_url is not None
        print(json.dumps(run_async(lambda: paired_round_trips(url, unsigned_url, n))), flush=True)
        return
    from rtlctl.base import signingkey
    from rtlctl.cli.runner import run_async

    if kind in SIGNED:
        signingkey.choose_text(PASSPHRASE)
    if kind == "signed-py":
        os.environ["RTLCTL_SIGNING_NATIVE"] = "0"  # the Python relay, as where it was not built
    if kind == "signed-thread":
        os.environ["RTLCTL_SIGNING_INLINE"] = "0"  # the native path's own reading thread
    if kind == "direct":
        from rtlctl.vehicle import opening

        async def no_relay(_url: str, _key: object) -> None:
            return None

        vars(opening)["open_relay"] = no_relay  # the name opening.py calls, not gate's
    if kind == "relay":
        from rtlctl.vehicle.signing.relay import SigningRelay

        def never(self: SigningRelay) -> bool:
            return False

        SigningRelay.can_step_aside = never  # type: ignore[method-assign]
    if test == "params":
        result = run_async(lambda: round_trips(url, n))
    else:
        watch = _watch_bench()
        result = run_async(lambda: watch.watch_loop(url, seconds))
    print(json.dumps(result), flush=True)


def one(kind: str, test: str, seconds: float, n: int, tmp: Path,
        latency_ms: float = 0.0) -> ChildResult:
    watch = _watch_bench()
    port = watch.free_port()
    key_file = tmp / "key"
    key_file.write_text(PASSPHRASE)
    key_file.chmod(0o600)
    args = ["--vehicle", "mc", "--gcs-port", str(port)]
    if test == "watch":
        args += ["--start", watch.START]
    if kind in SIGNED:
        args += ["--signing-key-file", str(key_file)]
    if latency_ms:
        args += ["--latency", f"{latency_ms:g}"]
    sim = subprocess.Popen([sys.executable, "-m", "rtlctl", "sim", *args], cwd=REPO,
                           stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run(
            [sys.executable, __file__, "--child", kind, test, f"udpin://127.0.0.1:{port}",
             "--seconds", str(seconds), "--round-trips", str(n)],
            cwd=REPO, capture_output=True, text=True, timeout=seconds + 120,
            env={**os.environ, "PYTHONPATH": str(REPO), "XDG_STATE_HOME": str(tmp / "state")},
        )
        if out.returncode != 0:
            raise SystemExit(f"{kind} {test} child failed:\n{out.stderr[-2000:]}")
        result: ChildResult = json.loads(out.stdout.strip().splitlines()[-1])
        return result
    finally:
        sim.terminate()
        sim.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="flight window per watch child")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of every kind")
    ap.add_argument("--round-trips", type=int, default=40, help="parameter round trips per child")
    ap.add_argument("--latency", type=float, default=0.0,
                    help="one-way link latency the sim adds, ms (a radio: 10-50; default loopback)")
    ap.add_argument("--paired", action="store_true",
                    help="only the round trip: signed and unsigned alternating in one process")
    ap.add_argument("--child", nargs=3, metavar=("KIND", "TEST", "URL"), help=argparse.SUPPRESS)
    ap.add_argument("--unsigned-url", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, test, url = args.child
        child(kind, test, url, args.seconds, args.round_trips, args.unsigned_url)
        return
    if args.paired:
        with tempfile.TemporaryDirectory() as tmp:
            paired(args.rounds, args.round_trips, Path(tmp), args.latency)
        return
    rt: dict[str, list[float]] = {k: [] for k in KINDS}  # every round trip, pooled
    rt_cpu: dict[str, list[float]] = {k: [] for k in KINDS}
    cpu: dict[str, list[float]] = {k: [] for k in KINDS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            # Every other round backwards: a load that drifts within a round favours no kind.
            for kind in KINDS if r % 2 == 0 else KINDS[::-1]:
                p = one(kind, "params", args.seconds, args.round_trips, Path(tmp), args.latency)
                w = one(kind, "watch", args.seconds, args.round_trips, Path(tmp), args.latency)
                rt[kind] += p["times_ms"]
                rt_cpu[kind].append(p["cpu_ms"])
                cpu[kind].append(w["cpu_s"] / w["wall_s"] * 60.0)
                print(f"round {r + 1} {kind:<13}: param round trip {p['median_ms']:6.2f} ms "
                      f"(CPU {p['cpu_ms']:.2f} ms); watch loop {cpu[kind][-1]:5.2f} CPU s / min "
                      "of flight", flush=True)
    med_rt = {k: statistics.median(v) for k, v in rt.items()}
    med_rt_cpu = {k: statistics.median(v) for k, v in rt_cpu.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    print()
    for kind in KINDS:
        print(f"{kind:<13}: param round trip {med_rt[kind]:6.2f} ms (median of {len(rt[kind])}; "
              f"CPU {med_rt_cpu[kind]:.2f} ms), watch loop {med_cpu[kind]:5.2f} CPU s / min "
              f"({med_cpu[kind] / 60 * 100:.1f} % of a core)")
    print()
    print("same-run ratios: of the pooled medians above; [in brackets: the median of the "
          "rounds' own ratios]")
    for a, b, note in (("signed", "unsigned", " (signed vs unsigned: target ≤ 1.1×)"),
                       ("unsigned", "direct", " (no key vs MAVSDK alone: target ≤ 1.1×)"),
                       ("signed-thread", "unsigned", " (the native path on its own thread: "
                        "udpout://, `return`)"),
                       ("signed-py", "unsigned", " (the Python relay signing: where the native "
                        "path was not built)"),
                       ("relay", "direct", " (the Python relay kept without a key)")):
        by_round_cpu = statistics.median(x / y for x, y in zip(rt_cpu[a], rt_cpu[b], strict=True))
        by_round_watch = statistics.median(x / y for x, y in zip(cpu[a], cpu[b], strict=True))
        print(f"{a + ' / ' + b:<22}: round trip {med_rt[a] / med_rt[b]:.2f}× (CPU "
              f"{med_rt_cpu[a] / med_rt_cpu[b]:.2f}× [{by_round_cpu:.2f}×]), watch CPU "
              f"{med_cpu[a] / med_cpu[b]:.2f}× [{by_round_watch:.2f}×]{note}")
    print()
    with tempfile.TemporaryDirectory() as tmp:  # the round trip again, both kinds in one process
        paired(args.rounds, args.round_trips, Path(tmp), args.latency)


if __name__ == "__main__":
    main()
