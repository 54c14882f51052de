"""The house's rules, checked on the source so they cannot silently rot.

The layers themselves are import-linter's contracts in pyproject.toml (`lint-imports`); this
file keeps only what import-linter cannot say: no circle between two files, no loose module,
the return logic's purity down to the standard library, and the linters' verdicts.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

from tests.import_graph import PKG, ROOT, cycles, graph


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


def test_the_layer_contracts_hold() -> None:
    lint = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert lint is not None, "import-linter is missing: pip install -e '.[test]'"
    result = subprocess.run([lint], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout, result.stdout


def test_no_circle_between_two_files() -> None:
    """Function-level imports count; `if TYPE_CHECKING:` imports do not (they never run)."""
    assert cycles(graph()) == []


def test_rtlctl_top_holds_only_the_entry_points() -> None:
    loose = sorted(p.name for p in PKG.glob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert loose == []


def test_return_logic_is_pure() -> None:
    """The core the simulator, `plan` and the fallback share: the standard library and each
    other only, so a sim flight can never disagree with a plan."""
    allowed = {"__future__", "math", "collections.abc", "dataclasses", "enum", "typing"}
    core = PKG / "core"
    base = PKG / "base"
    pure = {"rtlctl.core.returnlogic", "rtlctl.base.waypoints", "rtlctl.core.destination",
            "rtlctl.base.snapshot", "rtlctl.core.px4_release"}
    assert _imports(core / "returnlogic.py") <= allowed | {"rtlctl.core.destination"}
    assert _imports(base / "waypoints.py") <= allowed
    assert _imports(core / "destination.py") <= allowed | pure
    assert _imports(core / "px4_release.py") <= allowed | {"rtlctl.base.waypoints"}
    assert _imports(base / "snapshot.py") <= allowed | {"rtlctl.base.plaindata"}
    assert _imports(base / "plaindata.py") <= allowed
    assert _imports(core / "arducopter_rtl.py") <= allowed | pure - {"rtlctl.base.snapshot"}


def test_mavsdk_private_attributes_only_inside_vehicle() -> None:
    private = re.compile(r"\._(system|mavsdk)\b")
    offenders = [
        f"{p.relative_to(ROOT)}:{n}"
        for p in _modules()
        if p.relative_to(PKG).parts[0] != "vehicle"
        for n, line in enumerate(p.read_text().splitlines(), 1)
        if private.search(line)
    ]
    assert offenders == []


def test_autopilot_names_are_compared_only_in_autopilots() -> None:
    """A difference between autopilots lives in core/autopilots (one module per family)."""
    compare = re.compile(r"""[!=]=\s*["'](PX4|ArduPilot|ArduCopter)["']""")
    offenders = [
        f"{p.relative_to(ROOT)}:{n}"
        for p in _modules()
        if "autopilots" not in p.relative_to(PKG).parts
        for n, line in enumerate(p.read_text().splitlines(), 1)
        if compare.search(line)
    ]
    assert offenders == []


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


MAX_FUNCTION_LINES = 80


def test_no_function_over_80_lines_in_flows_and_cli() -> None:
    """The brief's limit: a command or a flow that does not fit on a screen hides its steps."""
    long: list[str] = []
    for package in ("flows", "cli"):
        for path in sorted((PKG / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    assert node.end_lineno is not None
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} {lines}")
    assert long == []
