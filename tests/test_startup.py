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
    loaded = set(_loaded_after("from rtlctl.cli import app"))
    assert sorted(m for m in HEAVY if m in loaded) == []


def test_a_command_line_loads_only_its_own_command_module() -> None:
    loaded = set(_loaded_after("from rtlctl.cli import load_commands\n"
                               "load_commands('set-params')"))
    modules = {m for m in loaded if m.startswith("rtlctl.cli.")}
    assert "rtlctl.cli.params" in modules
    assert not modules & {"rtlctl.cli.status", "rtlctl.cli.demo", "rtlctl.cli.plan",
                          "rtlctl.cli.check", "rtlctl.cli.ret", "rtlctl.cli.sim"}, modules


def test_the_command_map_names_the_module_that_registers_each_command() -> None:
    from rtlctl.cli import COMMAND_MODULES, _registered_name, app

    registered = {_registered_name(c): c.callback.__module__ for c in app.registered_commands}
    registered |= {str(g.name): g.typer_instance.registered_commands[0].callback.__module__
                   for g in app.registered_groups}
    assert {name: f"rtlctl.cli.{mod}" for name, mod in COMMAND_MODULES.items()} == registered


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
    assert proc.stderr.strip().splitlines() == [
        "rtlctl: interrupted (Ctrl-C) while starting; nothing was sent to the vehicle."]
