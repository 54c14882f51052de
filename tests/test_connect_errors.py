"""Connection failures through the real CLI: one line, the documented exit code, never a hang.

Processes get generous timeouts: the assertion is that they end (and how), not how fast.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from tests.conftest import wait_until
from tests.fake_px4 import fake_px4, free_udp_port

MAV_CMD_DO_SET_MODE = 176  # what MAVSDK sends for return_to_launch (mavsdk4-notes.md)

ROOT = Path(__file__).resolve().parents[1]
GENEROUS_S = 60


def _rtlctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtlctl", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=GENEROUS_S,
        env={k: v for k, v in os.environ.items() if k != "RTLCTL_CONNECT"},
    )


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def test_bad_url_is_exit_2_with_the_accepted_forms() -> None:
    result = _rtlctl("status", "--connect", "udpin://:14540", "--timeout", "1")
    assert result.returncode == 2
    line = _one_line(result.stderr)
    assert "udpin://127.0.0.1:14540" in line
    for form in ("udpin://HOST:PORT", "udpout://HOST:PORT", "tcpout://HOST:PORT", "serial:///dev/"):
        assert form in line


def test_unknown_scheme_is_exit_2() -> None:
    result = _rtlctl("status", "--connect", "http://127.0.0.1:80", "--timeout", "1")
    assert result.returncode == 2
    assert "unknown scheme" in _one_line(result.stderr)


def test_no_vehicle_is_exit_3_naming_the_url_and_what_to_check() -> None:
    url = f"udpin://127.0.0.1:{free_udp_port()}"
    result = _rtlctl("status", "--connect", url, "--timeout", "1")
    assert result.returncode == 3
    line = _one_line(result.stderr)
    assert url in line and "powered" in line and "--connect" in line
    assert result.stdout == ""


def test_port_held_by_another_program_is_exit_3_with_one_line() -> None:
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", port))
        result = _rtlctl("status", "--connect", f"udpin://127.0.0.1:{port}", "--timeout", "1")
    assert result.returncode == 3
    line = _one_line(result.stderr)
    assert "BIND_ERROR" in line and "already listens" in line and "--connect" in line


def test_missing_serial_device_is_exit_3_with_one_line() -> None:
    result = _rtlctl("status", "--connect", "serial:///dev/rtlctl-no-such-tty:57600", "-t", "1")
    assert result.returncode == 3
    line = _one_line(result.stderr)
    assert "serial:///dev/rtlctl-no-such-tty:57600" in line and "device exists" in line


def test_connect_url_from_environment() -> None:
    url = f"udpin://127.0.0.1:{free_udp_port()}"
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", "status", "--timeout", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=GENEROUS_S,
        env={**os.environ, "RTLCTL_CONNECT": url},
    )
    assert result.returncode == 3 and url in result.stderr


def _udp_bound(port: int) -> bool:
    """Whether some process has bound 127.0.0.1:`port` (Linux's /proc/net/udp): MAVSDK listening
    there means the command is past its imports and waiting for a vehicle."""
    want = f"0100007F:{port:04X}"
    try:
        table = Path("/proc/net/udp").read_text()
    except OSError:
        return False
    return any(line.split()[1] == want for line in table.splitlines()[1:] if line.split())


def test_ctrl_c_during_discovery_exits_130_with_one_line() -> None:
    port = free_udp_port()
    url = f"udpin://127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtlctl", "status", "--timeout", "30", "--connect", url],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # An event: the port is bound. rtlctl binds it as it starts (vehicle/prebind.py); MAVSDK
        # loads and discovery runs after it, and the SIGINT lands in one of them.
        if Path("/proc/net/udp").exists():
            wait_until(lambda: _udp_bound(port) or proc.poll() is not None, GENEROUS_S,
                       what="rtlctl listening for a vehicle")
        else:
            time.sleep(2.5)  # no way to see it: let it get into discovery
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=GENEROUS_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "interrupted" in _one_line(stderr)


_CANCEL_MID_CALL = textwrap.dedent(
    """
    import asyncio, sys
    from rtlctl.vehicle import connect

    async def main() -> None:
        async with connect(sys.argv[1], timeout_s=20) as vehicle:
            call = asyncio.ensure_future(vehicle.return_to_launch())  # never acknowledged
            await asyncio.sleep(0.5)
            call.cancel()
            try:
                await call
            except asyncio.CancelledError:
                pass
            # also leave a blocking parameter read in flight on purpose
            asyncio.ensure_future(vehicle.get_param("RTL_NO_SUCH"))
            await asyncio.sleep(0.2)
        print("left connect()", flush=True)

    asyncio.run(main())  # plain asyncio.run: the adapter must not rely on rtlctl's runner
    print("exited cleanly", flush=True)
    """
)


def test_cancel_mid_call_and_leave_never_hangs() -> None:
    port = free_udp_port()
    with fake_px4(port, answer_commands=False):
        result = subprocess.run(
            [sys.executable, "-c", _CANCEL_MID_CALL, f"udpin://127.0.0.1:{port}"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=GENEROUS_S,
        )
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == ["left connect()", "exited cleanly"]
    assert result.stderr == ""


def test_ctrl_c_with_a_call_in_flight_exits_130() -> None:
    """SIGINT while a MAVSDK call waits in C (pitfall 1) still ends the process."""
    port = free_udp_port()
    script = textwrap.dedent(
        """
        import asyncio, sys
        from rtlctl.cli.runner import run_command
        from rtlctl.vehicle import connect

        async def body() -> int:
            async with connect(sys.argv[1], timeout_s=20) as vehicle:
                print("connected", flush=True)
                await vehicle.return_to_launch()  # never acknowledged
            return 0

        try:
            run_command(body)
        except SystemExit as exc:
            raise
        except BaseException as exc:  # typer.Exit
            sys.exit(getattr(exc, "exit_code", 1))
        """
    )
    with fake_px4(port, answer_commands=False) as fake:
        proc = subprocess.Popen(
            [sys.executable, "-c", script, f"udpin://127.0.0.1:{port}"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert proc.stdout is not None
            assert proc.stdout.readline().strip() == "connected"
            wait_until(lambda: any(c == MAV_CMD_DO_SET_MODE for c, _p in list(fake.commands)),
                       GENEROUS_S, what="the Return call in flight")
            proc.send_signal(signal.SIGINT)
            _, stderr = proc.communicate(timeout=GENEROUS_S)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 130, stderr
    assert "interrupted" in _one_line(stderr)
