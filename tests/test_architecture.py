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


# The plain-data modules below the adapter: what rtlctl/vehicle may import from the rest of rtlctl.
_PLAIN_DATA = ("rtlctl.snapshot", "rtlctl.errors", "rtlctl.waypoints", "rtlctl.paramcodec")
# inputs: bounded parsing of what a user typed (URL ports, bauds); it imports only rtlctl.errors.
# selection, duplicates: the pure fleet rules the adapter applies while discovering vehicles.
_FLEET_RULES = ("rtlctl.selection", "rtlctl.duplicates")
_VEHICLE_MAY_IMPORT = (*_PLAIN_DATA, "rtlctl.inputs", *_FLEET_RULES)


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


def test_plain_data_modules_stay_plain() -> None:
    """What the adapter and the simulator share must not pull anything in behind them."""
    allowed = {"__future__", "math", "struct", "collections.abc", "dataclasses", "enum",
               "typing", *_PLAIN_DATA}
    for name in _PLAIN_DATA:
        path = PKG / f"{name.split('.')[-1]}.py"
        assert _imports(path) <= allowed, (name, _imports(path) - allowed)


def test_inputs_is_a_leaf() -> None:
    rtlctl_imports = {n for n in _imports(PKG / "inputs.py") if n.startswith("rtlctl")}
    assert rtlctl_imports <= {"rtlctl.errors"}


def test_fleet_rules_are_leaves() -> None:
    for name in _FLEET_RULES:
        path = PKG / f"{name.split('.')[-1]}.py"
        assert {n for n in _imports(path) if n.startswith("rtlctl")} <= {"rtlctl.errors"}, name


def test_return_logic_is_pure() -> None:
    allowed = {"__future__", "math", "collections.abc", "dataclasses", "enum", "typing"}
    assert _imports(PKG / "returnlogic.py") <= allowed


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
