"""The layering the README promises, checked on the source so it cannot silently rot."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_return_logic_is_pure() -> None:
    allowed = {"__future__", "math", "collections.abc", "dataclasses", "enum", "typing"}
    assert _imports(PKG / "returnlogic.py") <= allowed
    pure_data = {"rtlctl.returnlogic", "rtlctl.waypoints"}
    assert _imports(PKG / "arducopter_rtl.py") <= allowed | pure_data


@pytest.mark.skipif(shutil.which("ruff") is None, reason="ruff not installed")
def test_ruff_clean() -> None:
    result = subprocess.run(
        ["ruff", "check", "rtlctl", "tests", "bench"], cwd=ROOT, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_mypy_strict_clean() -> None:
    pytest.importorskip("mypy")
    result = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-error-summary"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr
