"""Run `rtlctl ARGS` in-process through the same `main()` the console script runs.

typer's CliRunner gives the isolation (stdin, stdout, stderr, environment); `main(argv)` gives
the production error mapping (click usage errors → one line, exit 2), so what a test sees here
is what a shell sees — at a few milliseconds a run instead of a Python start-up.
"""

from __future__ import annotations

import subprocess
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

from typer.testing import CliRunner

from rtlctl.cli import main

REPO = Path(__file__).resolve().parent.parent
DOCUMENTED_EXIT_CODES = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 74, 130})
COMMAND_LOG = r"^(cmd |param_set |mode |mission_)"  # what the sim logs for anything sent to it


@dataclass(frozen=True)
class Run:
    code: int
    stdout: str
    stderr: str
    traceback: str | None = None  # an exception that escaped main(): always a bug

    @property
    def stderr_lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip()]

    def is_one_line_error(self) -> bool:
        return (
            self.traceback is None
            and len(self.stderr_lines) == 1
            and "Traceback" not in self.stderr
            and self.stderr_lines[0].startswith("rtlctl: ")
        )


_runner = CliRunner()


def run_inproc(
    args: list[str], stdin: str | None = None, env: dict[str, str] | None = None
) -> Run:
    with _runner.isolation(input=stdin, env=env) as (out, err, _):
        code: int = 0
        escaped: str | None = None
        try:
            main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # a traceback is exactly what the tests look for
            escaped = traceback.format_exc()
            code = 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
        return Run(code, out.getvalue().decode(errors="replace"),
                   err.getvalue().decode(errors="replace"), escaped)


def run_subprocess(args: list[str], timeout_s: float = 60.0, cwd: Path | None = None) -> Run:
    proc = subprocess.run(
        [sys.executable, "-m", "rtlctl", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        stdin=subprocess.DEVNULL,
        cwd=str(cwd or REPO),
    )
    tb = proc.stderr if "Traceback" in proc.stderr else None
    return Run(proc.returncode, proc.stdout, proc.stderr, tb)
