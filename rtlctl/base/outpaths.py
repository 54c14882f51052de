"""Proving an output path writable before anything goes to the vehicle.

Exit 2 promises "nothing was sent": a `--record` folder typo found after Return was sent left
the vehicle returning and unwatched. So every output (`--record`, `--junit`, `-o`) is checked
first, by really trying — permissions alone do not tell (root, read-only mounts, /proc) —
without creating anything that stays or truncating a file that exists: an existing file is
opened for appending and closed, and a probe file is created and removed beside the target
(atomic writers put their temporary file there).
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from pathlib import Path

from rtlctl.base.errors import UsageError


def _problem(exc: OSError) -> str:
    if exc.errno == errno.ENAMETOOLONG:
        return "the file name is too long"
    return exc.strerror or str(exc)


def ensure_writable(path: str | Path, what: str, example: str) -> None:
    """Raise UsageError (exit 2) unless `path` can be written as a regular file.

    `what` names the option ("--record"), `example` a good file name for the message.
    """
    name = os.fspath(path)
    if not name or "\0" in name:
        raise UsageError(f"{what} {name!r}: not a file name; give a file such as {example}")
    target = Path(name)
    folder = target.parent if str(target.parent) else Path(".")
    try:
        st: os.stat_result | None = os.stat(name)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise UsageError(f"{what} {name}: {_problem(exc)}; give another path") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise UsageError(
                f"{what} {name} is a directory (a folder); give a file name such as {example}"
            )
        if not stat.S_ISREG(st.st_mode):
            raise UsageError(
                f"{what} {name} is not a regular file (a device or pipe); give a file such as "
                f"{example}"
            )
        try:  # append mode: proves the file writable without changing a byte of it
            os.close(os.open(name, os.O_WRONLY | os.O_APPEND))
        except OSError as exc:
            raise UsageError(
                f"{what} {name}: cannot write it ({_problem(exc)}); give another path"
            ) from None
    if not folder.is_dir():
        raise UsageError(f"{what} {name}: folder {folder} does not exist; create it first")
    probe: str | None = None
    try:
        fd, probe = tempfile.mkstemp(prefix=".rtlctl-probe-", suffix=".tmp", dir=folder)
        os.close(fd)
    except OSError as exc:
        raise UsageError(
            f"{what} {name}: cannot write it, folder {folder} is not writable ({_problem(exc)}); "
            "give another path"
        ) from None
    finally:
        if probe is not None:
            with contextlib.suppress(OSError):
                os.unlink(probe)


def write_atomically(path: str, text: str) -> None:
    """Write the whole file or nothing: temp file in the same directory, fsync, os.replace."""
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        raise UsageError(f"cannot write {path}: directory {directory} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror}; check the directory") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise UsageError(f"cannot write {path}: {exc.strerror}; nothing was written") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
