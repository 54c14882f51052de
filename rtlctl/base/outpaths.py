"""Every file rtlctl writes: proved writable first, then written by the one writer.

Exit 2 promises "nothing was sent": a `--record` folder typo found after Return was sent left
the vehicle returning and unwatched. So every output (`--record`, `--junit`, `-o`) is checked
first, by really trying — permissions alone do not tell (root, read-only mounts, /proc) —
without creating anything that stays or truncating a file that exists: an existing file is
opened for appending and closed, and a probe file is created and removed beside the target
(the writer puts its temporary file there; beside a symlink's target for a symlink).

Then `write_atomically` writes every whole file (profiles, rally files, JUnit, plots, the
sim's parameter store) and `open_stream` opens the one file written as it grows (a recording),
under one set of rules: a new file gets the mode the umask gives, a replaced file keeps its
mode, a symlink is written through to its target and stays a link.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from pathlib import Path
from typing import TextIO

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
    try:  # through a symlink the writers write its target: prove that one's folder
        folder = Path(os.path.dirname(_target_of(name)) or ".")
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


def _target_of(name: str) -> str:
    """The file a write to `name` lands in: through a symlink, the link's target (the link stays
    a link, as `echo > link` leaves it; replacing it with a regular file left its target stale
    — issue 20). A path that is no link is returned as given; a loop of links is refused."""
    target = name
    for _ in range(40):  # the kernel's own limit on links followed
        if not os.path.islink(target):
            return target
        link = os.readlink(target)
        target = os.path.join(os.path.dirname(target), link)
    raise OSError(errno.ELOOP, os.strerror(errno.ELOOP), name)


def _new_sibling(target: str) -> tuple[int, str]:
    """A fresh temporary file beside `target`, created as `open()` creates a file — mode 0666
    less the umask, so 0644 under 022 — which mkstemp's fixed 0600 was not: the profile handed
    to a colleague, the report the CI agent files, the plot on the team share were unreadable."""
    folder, base = os.path.split(target)
    for _ in range(100):
        tmp = os.path.join(folder, f".{base}.{os.urandom(4).hex()}.tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666), tmp
        except FileExistsError:
            continue
    raise OSError(errno.EEXIST, "no free temporary name beside it", target)


def _replace(target: str, data: bytes) -> None:
    """Temp file beside `target`, the data, fsync, os.replace, fsync of the folder: a reader
    (or a crash) sees the old file or the new one, never half of one."""
    try:
        st = os.stat(target)
    except FileNotFoundError:
        keep_mode: int | None = None
    else:
        if not stat.S_ISREG(st.st_mode):  # renaming over /dev/null or a folder is no write
            raise OSError(errno.EINVAL, "not a regular file", target)
        keep_mode = stat.S_IMODE(st.st_mode)  # a replaced file keeps the mode it had
    fd, tmp = _new_sibling(target)
    try:
        with os.fdopen(fd, "wb") as fh:
            if keep_mode is not None:
                os.fchmod(fh.fileno(), keep_mode)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # the rename itself survives a power loss
        dir_fd = os.open(os.path.dirname(target) or ".", os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def per_vehicle_path(path: Path, sysid: int) -> Path:
    """`flight.csv` -> `flight-sysid3.csv`: in a fleet each vehicle keeps its own record (one
    file written by every vehicle at once would hold none of them whole)."""
    return path.with_name(f"{path.stem}-sysid{sysid}{path.suffix}")


def write_atomically(path: str | os.PathLike[str], data: str | bytes, *, what: str = "") -> None:
    """THE writer of every file rtlctl writes whole (profiles, rally files, JUnit reports, plots,
    the simulator's parameter store): all of the file or none of it.

    A new file gets the mode the umask gives (0644 under 022); a file replaced keeps its mode;
    through a symlink the link's target is written and the link stays. Text is UTF-8 with the
    newlines as given. `what` names the option in the message ("--junit"). Raises UsageError
    (exit 2), the existing file untouched, when it cannot write.
    """
    name = os.fspath(path)
    head = f"{what} {name}" if what else name
    payload = data.encode("utf-8") if isinstance(data, str) else data
    try:
        target = _target_of(name)
        folder = os.path.dirname(target) or "."
        if not os.path.isdir(folder):
            raise UsageError(f"{head}: folder {folder} does not exist; create it first")
        _replace(target, payload)
    except OSError as exc:
        raise UsageError(
            f"{head}: cannot write it ({_problem(exc)}); nothing was written; give another path"
        ) from None


def open_stream(path: str | os.PathLike[str], *, what: str) -> TextIO:
    """Open a file written progressively (a `--record` during a flight) under the same rules as
    `write_atomically`: created with the umask's mode, an existing file keeps its mode, a symlink
    is written through. Not temp + rename: a recording must be readable under its own name while
    it grows (`tail -f`, `rtlctl plot` mid-flight) and must survive a crash under that name,
    where a temporary file would be left hidden and the flight lost; the caller flushes each
    line, so a crash loses at most the line being written."""
    name = os.fspath(path)
    try:
        fd = os.open(_target_of(name), os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC,
                     0o666)
    except OSError as exc:
        raise UsageError(
            f"{what} {name}: cannot write it ({_problem(exc)}); pick another path"
        ) from None
    return os.fdopen(fd, "w", encoding="utf-8", newline="")
