"""The docs cannot drift from the tool: every option of every command is named on that
command's page, the site builds with `mkdocs build --strict`, and the README stays a short
front door whose Quick start commands are the ones .ci/run and a newcomer run.

The option list comes from the typer app itself (rtlctl.cli registers every command), not
from parsing --help text, so a new option fails here until its page names it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import typer
import yaml

from rtlctl.cli import load_commands

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
COMMAND_PAGES = DOCS / "commands"
README = ROOT / "README.md"
README_MAX_LINES = 150

# Character for character: .ci/run runs the second one exactly.
QUICK_START = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install -q -e . && rtlctl demo",
    "python3 -m venv .venv && . .venv/bin/activate && pip install -q -e '.[test]' "
    "&& python -m pytest -q -n 4",
)


def _walk(command: Any, path: tuple[str, ...]) -> list[tuple[tuple[str, ...], Any]]:
    """Every command of the app with its path (`("rally", "set")`); groups included."""
    found = [(path, command)]
    if hasattr(command, "list_commands"):  # a group (typer vendors click: no click import)
        ctx = command.context_class(command)
        for name in command.list_commands(ctx):
            sub = command.get_command(ctx, name)
            if sub is not None:
                found += _walk(sub, (*path, name))
    return found


def _commands() -> list[tuple[tuple[str, ...], Any]]:
    return _walk(typer.main.get_command(load_commands()), ())


def _page_for(path: tuple[str, ...]) -> Path:
    """A command's page: its top-level name's (`rally set` is on rally.md); the root's
    options (`--version`) are on the commands overview."""
    return COMMAND_PAGES / f"{path[0] if path else 'index'}.md"


def _options(command: Any) -> list[Any]:
    """The options --help shows (not arguments, not hidden ones; --help itself is click's)."""
    return [
        p
        for p in command.params
        if p.param_type_name == "option" and not getattr(p, "hidden", False)
    ]


def _option_names(command: Any) -> list[str]:
    """What --help shows for each option: every spelling (`--yes`, `-y`, `--no-rc-override`)."""
    return [name for p in _options(command) for name in (*p.opts, *p.secondary_opts)]


def _named(option: str, text: str) -> bool:
    """`--all` is named by `--all` or `--all]`, not by `--all-vehicles` or `---all`."""
    return re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", text) is not None


def _missing_options() -> dict[Path, list[tuple[str, list[str], str]]]:
    """Per page: (command, the spellings it does not name, a table row ready to paste)."""
    missing: dict[Path, list[tuple[str, list[str], str]]] = {}
    for path, command in _commands():
        page = _page_for(path)
        text = page.read_text(encoding="utf-8") if page.is_file() else ""
        for option in _options(command):
            names = [*option.opts, *option.secondary_opts]
            absent = [name for name in names if not _named(name, text)]
            if absent:
                spelled = ", ".join(f"`{name}`" for name in names)
                row = f"| {spelled} | {' '.join((option.help or '').split())} |"
                where = " ".join(("rtlctl", *path))
                missing.setdefault(page, []).append((where, absent, row))
    return missing


def test_every_command_has_its_page() -> None:
    pages = {_page_for(path) for path, _ in _commands()}
    absent = sorted(str(p.relative_to(ROOT)) for p in pages if not p.is_file())
    assert not absent, "command pages missing: " + ", ".join(absent)


def test_every_option_of_every_command_is_named_on_its_page() -> None:
    missing = _missing_options()
    lines: list[str] = []
    for page, entries in sorted(missing.items()):
        names = ", ".join(f"{name} ({where})" for where, absent, _ in entries for name in absent)
        lines += [f"  {page.relative_to(ROOT)}: {names}", *(f"    {row}" for *_, row in entries)]
    if missing:
        report = "\n".join(lines)
        pytest.fail(f"options not named on their command's page (rows to paste):\n{report}")


def test_the_option_check_sees_subcommands_and_the_sim() -> None:
    """The walk must reach `rally set` and `sim`, or the check above would pass vacuously."""
    by_path = {" ".join(path): _option_names(cmd) for path, cmd in _commands()}
    assert "--dry-run" in by_path["rally set"]
    assert "--px4-version" in by_path["sim"]
    assert "--no-rc-override" in by_path["set-params"]
    assert not _named("--all", "--all-vehicles ---all")
    assert _named("--all", "`--all`, [--all]")


def test_readme_is_short_and_keeps_the_quick_start() -> None:
    text = README.read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most 150)"
    assert "## Quick start" in lines
    for command in QUICK_START:
        assert command in lines, f"README's Quick start lost this command, exactly: {command}"
    ci_run = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert QUICK_START[1] in ci_run


def test_the_quick_start_demo_finds_its_default_profile() -> None:
    """`rtlctl demo` with no option (Quick start command 1) needs examples/profiles/default.yaml
    from the clone; the move to flows/ once pointed it at rtlctl/examples (exit 2)."""
    from rtlctl.flows.demo import DEFAULT_PROFILE

    assert DEFAULT_PROFILE == ROOT / "examples" / "profiles" / "default.yaml"
    assert DEFAULT_PROFILE.is_file()


def test_readme_links_into_docs_exist() -> None:
    text = README.read_text(encoding="utf-8")
    targets = re.findall(r"\]\((docs/[^)#\s]+)", text)
    assert targets, "README links to no docs page"
    broken = [t for t in targets if not (ROOT / t).is_file()]
    assert not broken, f"README links to missing pages: {broken}"


def _nav_pages(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [page for item in node for page in _nav_pages(item)]
    if isinstance(node, dict):
        return [page for value in node.values() for page in _nav_pages(value)]
    return []


def test_every_docs_page_is_in_the_nav() -> None:
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))
    assert config["theme"]["name"] == "material"
    nav = set(_nav_pages(config["nav"]))
    pages = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")}
    assert pages - nav == set(), f"pages missing from mkdocs.yml's nav: {sorted(pages - nav)}"


@pytest.mark.timeout(600)
def test_mkdocs_build_strict(tmp_path: Path) -> None:
    site = tmp_path / "site"
    # Not -q: mkdocs counts warnings for --strict only when it logs them.
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "-f",
            str(ROOT / "mkdocs.yml"),
            "-d",
            str(site),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=540,
        check=False,
    )
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stdout}{result.stderr}"
    assert (site / "index.html").is_file()
    assert (site / "commands" / "rally" / "index.html").is_file()
