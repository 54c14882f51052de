"""Issue 9 §5: `rtlctl --help` starts fast because commands load their workflows when they run.

Checked on what a fresh interpreter has imported after `import rtlctl.cli` (the registration of
every command), not on a time: machines are noisy, the import list is not.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
HEAVY = ("mavsdk", "yaml", "rich.console", "rich.live", "asyncio", "pymavlink", "matplotlib",
         "pydantic.fields", "rtlctl.vehicle.connection")


def _loaded_after(code: str) -> list[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True,
                         text=True, timeout=60, check=True).stdout
    return list(json.loads(out.splitlines()[-1]))


def test_registering_every_command_loads_no_workflow_library() -> None:
    loaded = set(_loaded_after("import rtlctl.cli"))
    assert sorted(m for m in HEAVY if m in loaded) == []


def test_light_submodules_of_the_adapter_do_not_load_mavsdk() -> None:
    loaded = set(_loaded_after("import rtlctl.vehicle.urls, rtlctl.vehicle._threads"))
    assert "mavsdk" not in loaded


def test_the_adapter_still_loads_its_names_on_use() -> None:
    loaded = set(_loaded_after("from rtlctl.vehicle import connect, VehicleInfo"))
    assert "mavsdk" in loaded and "rtlctl.vehicle.connection" in loaded


def test_ctrl_c_while_the_cli_is_still_loading_is_one_line_exit_130() -> None:
    """A Ctrl-C that lands in the imports (a slow machine takes seconds) is the usual one line.

    The interrupt is raised by an import hook at the moment `rtlctl.cli` loads, so the test
    hits that window every time instead of racing a signal against the interpreter.
    """
    probe = (
        "import builtins, sys\n"
        "real = builtins.__import__\n"
        "def hook(name, *a, **k):\n"
        "    if name == 'rtlctl.cli':\n"
        "        raise KeyboardInterrupt\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = hook\n"
        "sys.argv = ['rtlctl', '--help']\n"
        "from rtlctl.__main__ import run\n"
        "run()\n"
    )
    proc = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip().splitlines() == ["rtlctl: interrupted (Ctrl-C)."]
