"""The layering the README promises, checked on the source so it cannot silently rot."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "rtlctl"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _modules() -> list[Path]:
    return sorted(PKG.rglob("*.py"))


def test_only_the_adapter_imports_mavsdk() -> None:
    offenders = [
        str(p.relative_to(ROOT))
        for p in _modules()
        if "vehicle" not in p.relative_to(PKG).parts[:1]
        and any(n == "mavsdk" or n.startswith("mavsdk.") for n in _imports(p))
    ]
    assert offenders == []


def test_simulator_never_imports_the_cli_or_mavsdk() -> None:
    offenders = [
        str(p.relative_to(ROOT))
        for p in (PKG / "sim").rglob("*.py")
        if any(n.startswith(("rtlctl.cli", "mavsdk", "rtlctl.vehicle")) for n in _imports(p))
    ]
    assert offenders == []


# The plain modules below the adapter: what rtlctl/vehicle may import from the rest of rtlctl.
_VEHICLE_MAY_IMPORT = (
    "rtlctl.snapshot",
    "rtlctl.errors",
    "rtlctl.waypoints",
    "rtlctl.paramcodec",
    "rtlctl.inputs",
    "rtlctl.mavmodes",
    "rtlctl.selection",  # the pure fleet rules the adapter applies while discovering vehicles
    "rtlctl.duplicates",
    "rtlctl.plaindata",  # quick_init: frozen dataclasses built at telemetry rates
)


def test_the_adapter_imports_nothing_above_it() -> None:
    """rtlctl/vehicle is the bottom layer: params/, fallback/, the monitor... build on it, never
    the other way round (TYPE_CHECKING imports included: a type is a dependency too)."""
    offenders = {
        str(p.relative_to(ROOT)): sorted(bad)
        for p in (PKG / "vehicle").rglob("*.py")
        if (bad := {
            n for n in _imports(p)
            if n.startswith("rtlctl")
            and not n.startswith("rtlctl.vehicle")
            and n not in _VEHICLE_MAY_IMPORT
        })
    }
    assert offenders == {}


def test_plain_modules_stay_plain() -> None:
    """What the adapter imports must not pull the rest of rtlctl in behind it: of rtlctl, these
    modules import only each other."""
    for name in _VEHICLE_MAY_IMPORT:
        path = PKG / f"{name.split('.')[-1]}.py"
        bad = {
            n for n in _imports(path)
            if n.startswith("rtlctl") and n not in _VEHICLE_MAY_IMPORT
        }
        assert bad == set(), (name, bad)


def test_return_logic_is_pure() -> None:
    allowed = {"__future__", "math", "collections.abc", "dataclasses", "enum", "typing"}
    pure_siblings = {
        "rtlctl.returnlogic", "rtlctl.waypoints", "rtlctl.destination", "rtlctl.snapshot"
    }
    assert _imports(PKG / "returnlogic.py") <= allowed | {"rtlctl.destination"}
    assert _imports(PKG / "waypoints.py") <= allowed
    assert _imports(PKG / "destination.py") <= allowed | pure_siblings
    assert _imports(PKG / "snapshot.py") <= allowed | {"rtlctl.plaindata"}
    assert _imports(PKG / "plaindata.py") <= allowed
    pure_data = {"rtlctl.returnlogic", "rtlctl.waypoints", "rtlctl.destination"}
    assert _imports(PKG / "arducopter_rtl.py") <= allowed | pure_data


def test_ruff_clean() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "rtlctl", "tests", "bench"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_mypy_strict_clean() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-error-summary"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr
