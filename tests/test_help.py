"""`rtlctl --help` and every registered subcommand's --help exit 0 (walks the typer app)."""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from rtlctl.cli import app


def _command_paths() -> list[list[str]]:
    root = typer.main.get_command(app)
    paths: list[list[str]] = []

    def walk(cmd: Any, prefix: list[str]) -> None:
        if hasattr(cmd, "list_commands"):  # a group (typer vendors click; no click import)
            ctx = cmd.context_class(cmd)
            for name in cmd.list_commands(ctx):
                sub = cmd.get_command(ctx, name)
                if sub is not None:
                    paths.append([*prefix, name])
                    walk(sub, [*prefix, name])

    walk(root, [])
    return paths


def test_top_level_help() -> None:
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0, result.output
    assert "Exit codes" in result.output


def test_status_is_registered() -> None:
    assert ["status"] in _command_paths()


@pytest.mark.parametrize("path", _command_paths(), ids=lambda p: " ".join(p))
def test_every_subcommand_help(path: list[str]) -> None:
    result = CliRunner().invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output



_EXIT_CODES_NOT_YET_DOCUMENTED: set[str] = set()


@pytest.mark.parametrize("path", _command_paths(), ids=lambda p: " ".join(p))
def test_every_subcommand_help_documents_its_exit_codes(path: list[str]) -> None:
    if " ".join(path) in _EXIT_CODES_NOT_YET_DOCUMENTED:
        pytest.xfail("help does not list exit codes yet")
    result = CliRunner().invoke(app, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Exit" in result.output, f"`rtlctl {' '.join(path)} --help` names no exit codes"


@pytest.mark.parametrize(
    "argv",
    [["status", "--timeout", "0"], ["bogus"], ["status", "--bogus"], ["sim", "--speedup", "x"]],
)
def test_click_usage_errors_are_one_line_exit_2(argv: list[str]) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "rtlctl", *argv], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtlctl: ") and "--help" in lines[0]
    assert "Traceback" not in result.stderr
