"""Issue 16 §5 / issue 20: every file rtlctl writes follows one set of creation rules.

A new file gets the mode the user's umask gives (0644 under 022, 0600 under 077 — not mkstemp's
fixed 0600); a file replaced keeps its own mode (0640 stays 0640); a symlink stays a symlink and
its target gets the content. Checked for each writer: profiles (`get-params -o`) and rally files
(`rally get -o`) through the real CLI against `rtlctl sim`, JUnit reports, plots, `--record`
recordings and the simulator's parameter store in-process.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO, SimProcess, start_sim

pytestmark = pytest.mark.timeout(180)

Writer = Callable[[Path], object]  # what it returns is not looked at


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def umask() -> Iterator[Callable[[int], None]]:
    """Set the process umask for one test; the old one is put back."""
    old = os.umask(0o022)
    os.umask(old)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(old)


def _no_leftovers(folder: Path, *names: str) -> None:
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)  # no temp file left


def _check_rules(tmp_path: Path, name: str, write: Writer,
                 set_mask: Callable[[int], None]) -> None:
    """The four rules for one writer; `write(path)` writes a non-empty file at `path`."""
    tmp_path.mkdir(exist_ok=True)
    for mask, want in ((0o022, 0o644), (0o077, 0o600)):
        folder = tmp_path / f"mask{mask:o}"
        folder.mkdir()
        set_mask(mask)
        write(folder / name)
        assert _mode(folder / name) == want, f"umask {mask:o}"
        _no_leftovers(folder, name)
    set_mask(0o022)
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / name).write_text("old\n")
    (existing / name).chmod(0o640)
    write(existing / name)
    assert _mode(existing / name) == 0o640
    assert (existing / name).read_bytes() not in (b"", b"old\n")
    _no_leftovers(existing, name)
    linked = tmp_path / "linked"
    (linked / "real").mkdir(parents=True)
    target = linked / "real" / name
    target.write_text("old\n")
    target.chmod(0o640)
    link = linked / name
    link.symlink_to(Path("real") / name)  # relative, as `ln -s` is usually used
    write(link)
    assert link.is_symlink() and os.readlink(link) == str(Path("real") / name)
    assert target.read_bytes() not in (b"", b"old\n")
    assert _mode(target) == 0o640
    _no_leftovers(linked, "real", name)
    _no_leftovers(linked / "real", name)


# ---------------------------------------------------------------- in-process writers


def test_write_atomically_text_and_bytes(tmp_path: Path,
                                         umask: Callable[[int], None]) -> None:
    from rtlctl.base.outpaths import write_atomically

    _check_rules(tmp_path / "text", "p.yaml", lambda p: write_atomically(p, "a: 1\n"), umask)
    _check_rules(tmp_path / "bytes", "i.png", lambda p: write_atomically(p, b"\x89PNG"), umask)


def test_a_dangling_symlink_creates_its_target(tmp_path: Path) -> None:
    from rtlctl.base.outpaths import write_atomically

    link = tmp_path / "p.yaml"
    link.symlink_to("made.yaml")
    write_atomically(link, "a: 1\n")
    assert link.is_symlink() and (tmp_path / "made.yaml").read_text() == "a: 1\n"


def test_a_symlink_loop_is_refused_and_left_alone(tmp_path: Path) -> None:
    from rtlctl.base.errors import UsageError
    from rtlctl.base.outpaths import write_atomically

    (tmp_path / "a").symlink_to("b")
    (tmp_path / "b").symlink_to("a")
    with pytest.raises(UsageError, match="cannot write it"):
        write_atomically(tmp_path / "a", "x", what="-o")
    assert (tmp_path / "a").is_symlink() and (tmp_path / "b").is_symlink()


def test_junit_report(tmp_path: Path, umask: Callable[[int], None]) -> None:
    from rtlctl.checklist.junit import write_junit

    xml = '<?xml version="1.0" encoding="UTF-8"?>\n<testsuites/>\n'
    _check_rules(tmp_path, "report.xml", lambda p: write_junit(p, xml), umask)


def test_plot_image(tmp_path: Path, umask: Callable[[int], None]) -> None:
    pytest.importorskip("matplotlib")  # the optional extra; the CLI test in test_plot needs it too
    from rtlctl.ui.plot import draw, read_recording

    src = tmp_path / "flight.csv"
    src.write_text("t_s,alt_rel_m,north_m,east_m,mode\n0,20,50,0,AUTO.RTL\n5,20,0,0,AUTO.RTL\n"
                   "9,0,0,0,AUTO.RTL\n")
    rec = read_recording(src)
    images = tmp_path / "images"
    images.mkdir()
    _check_rules(images, "return.png", lambda p: draw(rec, None, p), umask)


def test_record_is_streamed_under_the_same_rules(tmp_path: Path,
                                                 umask: Callable[[int], None]) -> None:
    from rtlctl.ui.record import Recorder

    def record(path: Path) -> None:
        with Recorder(path) as rec:
            rec.write({"t_s": 0.0, "alt_rel_m": 20.0})
            assert path.read_text().count("\n") == 2  # header + row on disk while it flies

    _check_rules(tmp_path, "flight.csv", record, umask)


def test_sim_parameter_store(tmp_path: Path, umask: Callable[[int], None]) -> None:
    from rtlctl.sim.params import ParamStore

    def store(path: Path) -> None:
        if path.exists() and path.read_text() == "old\n":
            path.write_text("{}")  # a store it can load: it refuses files not its own
        ParamStore("mc", path=path)

    _check_rules(tmp_path, "params.json", store, umask)
    assert "RTL_RETURN_ALT" in json.loads((tmp_path / "linked" / "real" / "params.json")
                                          .read_text())


# ---------------------------------------------------------------- through the real CLI


@pytest.fixture(scope="module")
def sim() -> Iterator[SimProcess]:
    proc = start_sim()
    try:
        yield proc
    finally:
        proc.stop()


def _cli(sim: SimProcess, mask: int, *args: str) -> Writer:
    def run(path: Path) -> None:
        proc = subprocess.run([sys.executable, "-m", "rtlctl", *args, "-o", str(path),
                               "--connect", sim.connect_url], capture_output=True, text=True,
                              timeout=120, stdin=subprocess.DEVNULL, cwd=str(REPO), umask=mask)
        assert proc.returncode == 0, proc.stderr
    return run


@pytest.mark.parametrize("args", [("get-params",), ("rally", "get")],
                         ids=["get-params", "rally-get"])
def test_cli_output_files(sim: SimProcess, tmp_path: Path, args: tuple[str, ...]) -> None:
    name = "field.params" if args[0] == "get-params" else "field.yaml"
    masks = {"mask": 0o022}

    def set_mask(mask: int) -> None:
        masks["mask"] = mask

    _check_rules(tmp_path, name, lambda p: _cli(sim, masks["mask"], *args)(p), set_mask)


def test_a_device_or_folder_is_never_renamed_over(tmp_path: Path) -> None:
    from rtlctl.base.errors import UsageError
    from rtlctl.base.outpaths import write_atomically

    (tmp_path / "d").mkdir()
    with pytest.raises(UsageError, match="not a regular file"):
        write_atomically(tmp_path / "d", "x", what="-o")
    assert (tmp_path / "d").is_dir() and list((tmp_path / "d").iterdir()) == []
    _no_leftovers(tmp_path, "d")


def test_no_other_writer_in_rtlctl() -> None:
    """One of each: files are created only in base/outpaths.py (issue 16 §5)."""
    import re

    writes = re.compile(r"mkstemp|NamedTemporaryFile|os\.replace|os\.rename|\.write_text\(|"
                        r"\.write_bytes\(|open\([^)]*[\"'][wax]b?\+?[\"']|os\.O_CREAT")
    offenders = [
        f"{path.relative_to(REPO)}:{n}"
        for path in sorted((REPO / "rtlctl").rglob("*.py"))
        if path != REPO / "rtlctl" / "base" / "outpaths.py"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if writes.search(line)
    ]
    assert offenders == []
