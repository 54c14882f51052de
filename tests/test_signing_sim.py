"""MAVLink 2 signing end to end: `rtlctl sim --signing-key-file`, rtlctl through its signing relay
(real MAVSDK over real UDP on 127.0.0.1), and pymavlink as an independent (signed or unsigned)
second ground station."""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from tests.conftest import REPO, SimFactory, SimProcess, wait_until
from tests.ports import free_udp_port
from tests.pymavlink_gcs import read_param

if TYPE_CHECKING:
    from rtlctl.base.selection import Selection
    from rtlctl.base.signingkey import SigningKey
    from rtlctl.vehicle.signing.relay import SigningRelay

pytestmark = pytest.mark.timeout(240)

PASSPHRASE = "crew-7 signing passphrase"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
SIGNS_MESSAGE = "this vehicle signs its messages: pass --signing-key"
FLOAT = 9


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(PASSPHRASE + "\n")
    path.chmod(0o600)
    return path


@pytest.fixture
def state_home(tmp_path: Path) -> Path:
    return tmp_path / "state"


# What carries the signed link (status's "relay"): MAVSDK's own socket calls on a udpin://
# link, native.py's reading thread where they cannot be redirected, the Python relay where the
# native path was not built.
CARRIERS = ["inline", "native", "python"]


def rtlctl(state_home: Path, *args: str, key: str | None = None, carrier: str = "inline",
           timeout_s: float = 150) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "RTLCTL_SIGNING_KEY"}
    env["XDG_STATE_HOME"] = str(state_home)
    env["RTLCTL_SIGNING_NATIVE"] = "0" if carrier == "python" else "1"
    env["RTLCTL_SIGNING_INLINE"] = "1" if carrier == "inline" else "0"
    if key is not None:
        env["RTLCTL_SIGNING_KEY"] = key
    return subprocess.run([sys.executable, "-m", "rtlctl", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout_s,
                          stdin=subprocess.DEVNULL)


def signing_sim(sim_factory: SimFactory, key_file: Path, **kwargs: Any) -> SimProcess:
    extra = list(kwargs.pop("extra_args", ()))
    return sim_factory(extra_args=[*extra, "--signing-key-file", str(key_file)], **kwargs)


@contextmanager
def gcs(port: int, key: bytes | None) -> Iterator[Any]:
    """pymavlink on 127.0.0.1:`port`, signing with `key` (mavutil's own setup_signing)."""
    m: Any = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250,
                                        source_component=190)
    try:
        if key is not None:
            m.setup_signing(key, sign_outgoing=True, link_id=7)
        assert m.wait_heartbeat(timeout=10) is not None
        yield m
    finally:
        m.close()


def param_set(m: Any, name: str, value: float) -> bytes:
    """Send PARAM_SET as pymavlink packs it (signed if set up); returns the bytes sent."""
    msg = m.mav.param_set_encode(1, 1, name.encode(), value, FLOAT)
    buf = bytes(msg.pack(m.mav))
    m.mav.seq = (m.mav.seq + 1) % 256
    m.write(buf)
    return buf


def param_lines(sim: SimProcess) -> list[str]:
    return [ln for ln in sim.log_lines() if ln.startswith("param_set ")]


def test_unsigned_param_set_changes_nothing_and_is_counted(
    sim_factory: SimFactory, key_file: Path
) -> None:
    port = free_udp_port()
    sim = signing_sim(sim_factory, key_file, gcs_ports=[port])
    with gcs(port, None) as m:
        assert m.mav.signing.sig_count > 0  # the sim signs what it sends
        param_set(m, "RTL_RETURN_ALT", 77.0)
        sim.wait_for(r"^signing rejected PARAM_SET from 250/190 \(unsigned", 15)
        assert read_param(m, "RTL_RETURN_ALT", timeout_s=2) is None  # unsigned reads ignored too
    assert sim.param("RTL_RETURN_ALT") == 30.0
    assert not param_lines(sim)
    assert sim.stats()["signing"]["rejected"]["unsigned"] >= 2


def test_without_the_key_rtlctl_names_signing_exit_11_and_writes_nothing(
    sim_factory: SimFactory, key_file: Path, state_home: Path
) -> None:
    sim = signing_sim(sim_factory, key_file)
    result = rtlctl(state_home, "set-params", "--return-alt", "55", "--yes", "--connect",
                    sim.connect_url)
    assert result.returncode == 11, result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and SIGNS_MESSAGE in lines[0] and "Traceback" not in result.stderr
    assert not param_lines(sim) and sim.param("RTL_RETURN_ALT") == 30.0
    assert not state_home.exists()  # no key, no signing state written either


@pytest.mark.parametrize("carrier", CARRIERS)
def test_with_the_key_set_params_lands_as_an_independent_signed_client_reads_it(
    sim_factory: SimFactory, key_file: Path, state_home: Path, carrier: str
) -> None:
    ports = [free_udp_port(), free_udp_port()]
    sim = signing_sim(sim_factory, key_file, gcs_ports=ports)
    result = rtlctl(state_home, "set-params", "--return-alt", "55", "--yes", "--json",
                    "--connect", sim.connect_url, key=PASSPHRASE, carrier=carrier)
    assert result.returncode == 0, result.stderr
    with gcs(ports[1], KEY) as m:
        assert read_param(m, "RTL_RETURN_ALT") == (55.0, FLOAT)
    assert PASSPHRASE not in result.stdout + result.stderr
    assert KEY.hex() not in result.stdout + result.stderr
    assert "signing rejected" not in "\n".join(sim.log_lines())
    state = (state_home / "rtlctl" / "signing.json").read_text()
    assert PASSPHRASE not in state and KEY.hex() not in state


def test_a_wrong_key_fails_naming_signing(
    sim_factory: SimFactory, key_file: Path, state_home: Path
) -> None:
    sim = signing_sim(sim_factory, key_file)
    result = rtlctl(state_home, "status", "--connect", sim.connect_url, key="not the key")
    assert result.returncode == 11, result.stderr
    assert "signed with another key" in result.stderr and "signing" in result.stderr
    assert "not the key" not in result.stderr


def test_a_replayed_signed_packet_is_ignored(sim_factory: SimFactory, key_file: Path) -> None:
    port = free_udp_port()
    sim = signing_sim(sim_factory, key_file, gcs_ports=[port])
    with gcs(port, KEY) as m:
        captured = param_set(m, "RTL_RETURN_ALT", 41.0)
        wait_until(lambda: sim.param("RTL_RETURN_ALT") == 41.0, 15, what="the signed write")
        param_set(m, "RTL_RETURN_ALT", 52.0)
        wait_until(lambda: sim.param("RTL_RETURN_ALT") == 52.0, 15, what="the second write")
        m.write(captured)  # an attacker replays what it recorded
        sim.wait_for(r"^signing rejected PARAM_SET from 250/190 \(replayed", 15)
    assert sim.param("RTL_RETURN_ALT") == 52.0


def test_return_watch_to_touchdown_with_the_key(
    sim_factory: SimFactory, key_file: Path, state_home: Path
) -> None:
    sim = signing_sim(sim_factory, key_file, start=(60.0, 0.0, 20.0), speedup=20)
    result = rtlctl(state_home, "return", "--watch", "--yes", "--connect", sim.connect_url,
                    "--signing-key-file", str(key_file))
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr
    assert "result: landed" in result.stdout
    assert "signing rejected" not in "\n".join(sim.log_lines())
    assert PASSPHRASE not in result.stdout + result.stderr


@pytest.mark.parametrize("carrier", CARRIERS)
def test_a_fleet_of_3_on_one_link_with_one_key(
    sim_factory: SimFactory, key_file: Path, state_home: Path, carrier: str
) -> None:
    sim = signing_sim(sim_factory, key_file, extra_args=["--fleet", "3"])
    result = rtlctl(state_home, "set-params", "--all", "--return-alt", "44", "--yes",
                    "--connect", sim.connect_url, key=PASSPHRASE, carrier=carrier)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr
    status = rtlctl(state_home, "status", "--all", "--json", "--connect", sim.connect_url,
                    key=PASSPHRASE, carrier=carrier)
    assert status.returncode == 0, status.stderr
    reports = json.loads(status.stdout)
    assert [r["vehicle"]["sysid"] for r in reports] == [1, 2, 3]
    assert all(r["rtl_params"]["RTL_RETURN_ALT"]["value"] == 44 for r in reports)
    assert all(r["signing"]["signing"] and r["signing"]["accepted"] > 0 for r in reports)
    assert {r["signing"]["relay"] for r in reports} == {carrier}
    assert PASSPHRASE not in status.stdout and KEY.hex() not in status.stdout


@pytest.mark.parametrize("carrier", CARRIERS)
def test_status_counts_what_the_relay_drops(
    sim_factory: SimFactory, key_file: Path, state_home: Path, carrier: str
) -> None:
    """An unsigned stranger on the link (a second, unsigned sim at another system id) is
    dropped and counted; the signing vehicle is shown."""
    port = free_udp_port()
    signing_sim(sim_factory, key_file, gcs_ports=[port])
    sim_factory(gcs_ports=[port], sysid=9)
    result = rtlctl(state_home, "status", "--json", "--connect", f"udpin://127.0.0.1:{port}",
                    key=PASSPHRASE, carrier=carrier)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["vehicle"]["sysid"] == 1
    assert report["signing"]["dropped_unsigned"] > 0 and report["signing"]["accepted"] > 0
    assert report["signing"]["relay"] == carrier


def test_signing_setup_makes_an_unsigned_vehicle_refuse_unsigned_writes(
    sim_factory: SimFactory, state_home: Path
) -> None:
    ports = [free_udp_port(), free_udp_port()]
    sim = sim_factory(gcs_ports=ports)
    before = rtlctl(state_home, "signing", "status", "--json", "--connect", sim.connect_url)
    assert before.returncode == 0, before.stderr
    assert json.loads(before.stdout) == {"sysid": 1, "signs": False, "accepts_unsigned": True,
                                         "key_verifies": None}
    env_key = {"RTLCTL_NEW_SIGNING_KEY": PASSPHRASE}
    setup = subprocess.run(
        [sys.executable, "-m", "rtlctl", "signing", "setup", "--yes", "--connect",
         sim.connect_url], cwd=REPO, capture_output=True, text=True, timeout=120,
        env={**os.environ, "XDG_STATE_HOME": str(state_home), **env_key},
        stdin=subprocess.DEVNULL)
    assert setup.returncode == 0, setup.stderr
    assert "USB" in subprocess.run(
        [sys.executable, "-m", "rtlctl", "signing", "setup", "--help"], cwd=REPO,
        capture_output=True, text=True, timeout=60).stdout
    sim.wait_for(r"^signing set up$", 10)
    assert PASSPHRASE not in "\n".join(sim.log_lines()) + setup.stdout + setup.stderr
    with gcs(ports[1], None) as m:
        param_set(m, "RTL_RETURN_ALT", 66.0)
        sim.wait_for(r"^signing rejected PARAM_SET from 250/190 \(unsigned", 15)
    assert sim.param("RTL_RETURN_ALT") == 30.0
    after = rtlctl(state_home, "signing", "status", "--json", "--connect", sim.connect_url,
                   key=PASSPHRASE)
    assert json.loads(after.stdout) == {"sysid": 1, "signs": True, "accepts_unsigned": False,
                                        "key_verifies": True}
    off = rtlctl(state_home, "signing", "disable", "--yes", "--connect", sim.connect_url,
                 key=PASSPHRASE)
    assert off.returncode == 0, off.stderr
    sim.wait_for(r"^signing disabled$", 10)


def test_setup_without_a_terminal_needs_yes_and_sends_nothing(
    sim_factory: SimFactory, state_home: Path
) -> None:
    sim = sim_factory()
    result = rtlctl(state_home, "signing", "setup", "--key", "x" * 20, "--connect",
                    sim.connect_url)
    assert result.returncode == 2 and "--yes" in result.stderr, result.stderr
    assert "xxxxxxxxxxxxxxxxxxxx" not in result.stderr
    assert not [ln for ln in sim.log_lines() if ln.startswith("signing")]


def test_a_key_file_others_may_read_is_refused(tmp_path: Path, state_home: Path) -> None:
    path = tmp_path / "open.key"
    path.write_text(PASSPHRASE)
    path.chmod(0o644)
    result = rtlctl(state_home, "status", "--connect", f"udpin://127.0.0.1:{free_udp_port()}",
                    "--signing-key-file", str(path))
    assert result.returncode == 2 and "chmod 600" in result.stderr, result.stderr
    assert PASSPHRASE not in result.stderr


def _cmdlines(pid: int) -> list[bytes]:
    """The command lines of `pid` and all its descendants (Linux /proc)."""
    lines, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            lines.append(Path(f"/proc/{p}/cmdline").read_bytes())
            children = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            continue
        todo += [int(c) for c in children]
    return lines


def test_the_key_is_in_no_process_list_output_or_record(
    sim_factory: SimFactory, key_file: Path, state_home: Path, tmp_path: Path
) -> None:
    sim = signing_sim(sim_factory, key_file, start=(40.0, 0.0, 15.0), speedup=20)
    record = tmp_path / "flight.csv"
    env = {**os.environ, "XDG_STATE_HOME": str(state_home), "RTLCTL_SIGNING_KEY": PASSPHRASE}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "return", "--watch", "--yes", "--json", "--record",
         str(record), "--connect", sim.connect_url], cwd=REPO, env=env, text=True,
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen: list[bytes] = []
    try:
        while proc.poll() is None:
            seen += _cmdlines(proc.pid)
            time.sleep(0.2)
        out, err = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert seen, "the running rtlctl was never seen"
    texts = [out, err, record.read_text() if record.exists() else "",
             (state_home / "rtlctl" / "signing.json").read_text(), "\n".join(sim.log_lines())]
    texts += [b.decode(errors="replace") for b in seen]
    for text in texts:
        assert PASSPHRASE not in text and KEY.hex() not in text
        assert not re.search(KEY.hex(), text, re.IGNORECASE)


def test_help_warns_that_an_argv_key_shows_in_ps_and_never_shows_the_key() -> None:
    result = subprocess.run([sys.executable, "-m", "rtlctl", "status", "--help"], cwd=REPO,
                            capture_output=True, text=True, timeout=60,
                            env={**os.environ, "RTLCTL_SIGNING_KEY": PASSPHRASE})
    text = " ".join(result.stdout.split())
    assert "--signing-key" in text and "(ps)" in text and "RTLCTL_SIGNING_KEY" in text
    assert PASSPHRASE not in result.stdout + result.stderr


# ------------------------------------------------- without a key: the relay steps aside


async def _write_without_key(url: str, selection: Selection, value: float,
                             monkeypatch: pytest.MonkeyPatch) -> list[dict[str, object]]:
    """connect_fleet without a key, the relay it opened kept for inspection; every chosen
    vehicle gets RTL_RETURN_ALT = value (set_param waits for the vehicle's echo)."""
    from rtlctl.base import signingkey
    from rtlctl.base.paramcodec import ParamType
    from rtlctl.vehicle import connect_fleet, opening
    from rtlctl.vehicle.signing.gate import open_relay  # what opening calls

    signingkey.forget()
    relays: list[SigningRelay | None] = []

    async def keep(url: str, key: SigningKey | None) -> tuple[SigningRelay, str] | None:
        opened = await open_relay(url, key)
        relays.append(opened[0] if opened is not None else None)
        return opened

    monkeypatch.setattr(opening, "open_relay", keep)
    async with connect_fleet(url, timeout_s=15, selection=selection) as vehicles:
        assert relays and relays[0] is not None  # the relay listened while choosing
        assert not relays[0].is_open  # ... and then left: MAVSDK has the link itself
        for vehicle in vehicles:
            await vehicle.set_param("RTL_RETURN_ALT", value, ParamType.FLOAT)
            assert (await vehicle.get_param("RTL_RETURN_ALT")).value == value
        stats: list[dict[str, object]] = []
        for v in vehicles:
            assert v.link_stats is not None
            stats.append(v.link_stats.as_dict())
        return stats


def test_without_a_key_the_relay_steps_aside_and_writes_land(
    sim_factory: SimFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    import asyncio

    from rtlctl.base.selection import Selection

    sim = sim_factory()
    stats = asyncio.run(_write_without_key(sim.connect_url, Selection(), 61.0, monkeypatch))
    wait_until(lambda: sim.param("RTL_RETURN_ALT") == 61.0, 15, what="the write after handover")
    assert stats == [{"signing": False, "accepted": 0, "dropped_unsigned": 0,
                      "dropped_bad_signature": 0, "dropped_replayed": 0}]  # status: "off"


def test_without_a_key_a_fleet_of_3_after_the_relay_stepped_aside(
    sim_factory: SimFactory, monkeypatch: pytest.MonkeyPatch, state_home: Path
) -> None:
    import asyncio

    from rtlctl.base.selection import Selection

    sim = sim_factory(extra_args=["--fleet", "3"])
    stats = asyncio.run(_write_without_key(sim.connect_url, Selection.of(all_=True), 47.0,
                                           monkeypatch))
    assert len(stats) == 3
    result = rtlctl(state_home, "status", "--all", "--json", "--connect", sim.connect_url)
    assert result.returncode == 0, result.stderr
    reports = json.loads(result.stdout)
    assert [r["rtl_params"]["RTL_RETURN_ALT"]["value"] for r in reports] == [47, 47, 47]


def _stranger_frames(captured: bytes) -> dict[str, bytes]:
    """What someone else on the network sends rtlctl's port, as the vehicle (system id 1):
    an unsigned HEARTBEAT claiming Return, one signed with another key, and a signed frame of
    the vehicle's recorded earlier (its timestamp is older than what rtlctl has heard since)."""
    spoof = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = spoof.heartbeat_encode(2, 12, 157, (4 << 16) | (5 << 24), 4)
    unsigned = bytes(heartbeat.pack(spoof))
    spoof.signing.secret_key = hashlib.sha256(b"someone else's key").digest()
    spoof.signing.link_id, spoof.signing.sign_outgoing = 0, True
    spoof.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
    wrong_key = bytes(spoof.heartbeat_encode(2, 12, 157, 0, 4).pack(spoof))
    return {"dropped_unsigned": unsigned, "dropped_bad_signature": wrong_key,
            "dropped_replayed": captured}


@pytest.mark.parametrize("carrier", CARRIERS)
def test_what_a_stranger_sends_rtlctl_is_dropped_and_counted(
    sim_factory: SimFactory, key_file: Path, state_home: Path, carrier: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Once the vehicle is chosen (inline: in MAVSDK's own socket calls), frames sent to
    rtlctl's port unsigned, with another key or replayed are dropped and counted, and the
    vehicle still answers."""
    import asyncio
    import socket

    from rtlctl.base import signingkey
    from rtlctl.vehicle import connect

    ports = [free_udp_port(), free_udp_port()]
    sim = signing_sim(sim_factory, key_file, gcs_ports=ports)
    with gcs(ports[1], KEY) as m:  # an independent signed station records a vehicle frame
        captured = bytes(m.recv_match(type="HEARTBEAT", blocking=True, timeout=10).get_msgbuf())
    frames = _stranger_frames(captured)
    monkeypatch.setenv("XDG_STATE_HOME", str(state_home))
    monkeypatch.setenv("RTLCTL_SIGNING_NATIVE", "0" if carrier == "python" else "1")
    monkeypatch.setenv("RTLCTL_SIGNING_INLINE", "1" if carrier == "inline" else "0")

    async def attacked() -> dict[str, object]:
        signingkey.choose_text(PASSPHRASE)
        try:
            async with connect(sim.connect_url, 30) as vehicle:
                stats = vehicle.link_stats
                assert stats is not None
                before = stats.as_dict()
                assert before["relay"] == carrier, before
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
                    deadline = time.monotonic() + 60
                    while not all(int(str(stats.as_dict()[k])) > int(str(before[k]))
                                  for k in frames):
                        assert time.monotonic() < deadline, stats.as_dict()
                        for frame in frames.values():
                            stranger.sendto(frame, ("127.0.0.1", ports[0]))
                        await asyncio.sleep(0.05)  # the stranger's pace, not a wait
                value = await vehicle.get_param("RTL_RETURN_ALT")
                assert value.value == sim.param("RTL_RETURN_ALT")
                return stats.as_dict()
        finally:
            signingkey.forget()

    from rtlctl.cli.runner import run_async

    after = run_async(attacked)
    assert after["accepted"] and after["relay"] == carrier
