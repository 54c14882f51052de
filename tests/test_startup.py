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
