"""The process's own streams, made so that nothing a terminal, a pipe or a disk does to them can
break a command: installed once by the console entry (rtlctl/__main__.py), before any output.

- A terminal that is not UTF-8 gets ASCII (or its own charset) with one table of fallbacks for
  the few symbols rtlctl prints (FALLBACKS), applied by a codec error handler, so no print needs
  to know about it.
- A stream closed at start (`>&-`, `<&-`, `2>&-`) has its descriptor held by /dev/null, so the
  next socket MAVSDK opens cannot become "stdout"; a closed stdout then fails like a full disk.
- A write that fails (EPIPE from `| head -1`, ENOSPC from /dev/full, EBADF from a closed stdout)
  never raises into the command: the first failure is remembered, later output is dropped, and
  the work goes on. What it means is decided in one place: `exit_code()` (a broken pipe after
  the work is the reader having read enough, exit 0 as `git log | head -1`; any other lost
  output is EX_IOERR, 74) and `require_output()` (a command about to change the vehicle stops
  first if its output is already gone: nobody would see what it did).
"""

from __future__ import annotations

import codecs
import contextlib
import errno
import io
import os
import select
import sys
from dataclasses import dataclass

from rtlctl.base.errors import ExitCode, OutputError

# Every non-ASCII symbol rtlctl's own text prints, and what an ASCII terminal gets instead.
FALLBACKS: dict[str, str] = {
    "\u2014": "-",  # — em dash
    "\u2013": "-",  # – en dash
    "\u2248": "~",  # ≈
    "\u2192": "->",  # →
    "\u2190": "<-",  # ←
    "\u2191": "^",  # ↑
    "\u2193": "v",  # ↓
    "\u2713": "ok",  # ✓
    "\u2714": "ok",  # ✔
    "\u2717": "x",  # ✗
    "\u2718": "x",  # ✘
    "\u00d7": "x",  # ×
    "\u2264": "<=",  # ≤
    "\u2265": ">=",  # ≥
    "\u00b1": "+/-",  # ±
    "\u00b0": " deg",  # °
    "\u2026": "...",  # …
    "\u2022": "*",  # •
    "\u00b7": ".",  # ·
    "\u2212": "-",  # − minus
    "\u2018": "'", "\u2019": "'", "\u201c": '"', "\u201d": '"',
    "\u00a0": " ",
    "\u2500": "-", "\u2502": "|", "\u2588": "#", "\u2591": ".", "\u2592": ":", "\u2593": "#",
    "\u25b2": "^", "\u25bc": "v", "\u25cf": "o", "\u25cb": "o", "\u2605": "*",
}
ERRORS = "rtlctl-fallback"
ASCII = "rtlctl-ascii"


def _fallback(exc: UnicodeError) -> tuple[str, int]:
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    text = exc.object[exc.start:exc.end]
    return "".join(FALLBACKS.get(ch, "?") for ch in text), exc.end


class _AsciiEncoder(codecs.IncrementalEncoder):
    def encode(self, text: str, final: bool = False) -> bytes:
        return text.encode("ascii", ERRORS)


def _ascii_codec(name: str) -> codecs.CodecInfo | None:
    """ASCII with the fallbacks, under a name click does not take for a misconfigured stream
    (it re-wraps an 'ascii' stdout as UTF-8, which an ASCII terminal shows as garbage)."""
    if name.replace("_", "-") != ASCII:
        return None
    return codecs.CodecInfo(
        encode=lambda s, errors="strict": (s.encode("ascii", ERRORS), len(s)),
        decode=lambda b, errors="strict": codecs.ascii_decode(b, errors),
        incrementalencoder=_AsciiEncoder,
        incrementaldecoder=codecs.lookup("ascii").incrementaldecoder,
        name=ASCII,
    )


@dataclass
class Lost:
    """The first failed write on a stream: why, and whether the command's work was done."""

    stream: str
    errno: int
    reason: str

    @property
    def broken_pipe(self) -> bool:
        return self.errno == errno.EPIPE


_lost: dict[str, Lost] = {}


class _GuardedRaw(io.RawIOBase):
    """A file descriptor whose failed writes are remembered and then swallowed."""

    def __init__(self, fd: int, name: str) -> None:
        super().__init__()
        self._fd = fd
        self._name = name

    def writable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self._fd

    def isatty(self) -> bool:
        try:
            return os.isatty(self._fd)
        except OSError:
            return False

    def write(self, data: object) -> int:
        view = memoryview(data)  # type: ignore[arg-type]
        if self._name not in _lost:
            try:
                done = 0
                while done < len(view):
                    try:
                        done += os.write(self._fd, view[done:])
                    except BlockingIOError:  # a non-blocking terminal (ssh): wait, not lose
                        select.select([], [self._fd], [], 1.0)
            except OSError as exc:
                _lost[self._name] = Lost(self._name, exc.errno or 0, _reason(exc))
        return len(view)

    def close(self) -> None:  # the descriptor belongs to the process, not to this object
        super().close()


def _reason(exc: OSError) -> str:
    if exc.errno == errno.EPIPE:
        return "was closed by its reader (broken pipe)"
    if exc.errno == errno.EBADF:
        return "is closed"
    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return "is on a full disk"
    return f"failed: {exc.strerror or exc}"


def _usable(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return False
    return True


def _hold(fd: int, flags: int) -> None:
    """Put /dev/null on a closed descriptor so no socket or file opened later takes it."""
    null = os.open(os.devnull, flags)
    if null != fd:
        os.dup2(null, fd)
        os.close(null)


def _encoding_of(stream: object) -> str:
    encoding = getattr(stream, "encoding", None) or "ascii"
    try:
        name = codecs.lookup(encoding).name
    except LookupError:
        return ASCII
    if name == "ascii" or name.startswith(("utf-16", "utf-32")):
        return ASCII  # no terminal speaks UTF-16: ASCII is what every one can show
    return encoding


def _guarded(fd: int, name: str, old: object) -> io.TextIOWrapper:
    raw = _GuardedRaw(fd, name)
    tty = raw.isatty()
    buffered = io.BufferedWriter(raw)
    encoding = _encoding_of(old)
    # python -u / PYTHONUNBUFFERED leave their mark on the stream they made
    unbuffered = name == "stderr" or bool(getattr(old, "write_through", False))
    return io.TextIOWrapper(buffered, encoding=encoding, errors=ERRORS,
                            line_buffering=tty or unbuffered, write_through=unbuffered)


_installed: list[bool] = []


def install() -> None:
    """Make stdin, stdout and stderr safe for the rest of the process (the console entry only:
    in-process test runners bring their own streams)."""
    if _installed:
        return
    _installed.append(True)
    codecs.register_error(ERRORS, _fallback)
    codecs.register(_ascii_codec)
    if not _usable(0):
        _hold(0, os.O_RDONLY)
        sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False))
    for fd, name in ((1, "stdout"), (2, "stderr")):
        old = getattr(sys, name)
        if not _usable(fd):
            _hold(fd, os.O_RDONLY)  # writes to it now fail: the output is lost, and we say so
            _lost[name] = Lost(name, errno.EBADF, "is closed")
        if old is not None:
            with contextlib.suppress(OSError, ValueError):
                old.flush()
        setattr(sys, name, _guarded(fd, name, old))


def lost(stream: str = "stdout") -> Lost | None:
    """The first failed write on `stream` so far (flushing what is pending first)."""
    target = getattr(sys, stream, None)
    if _installed and target is not None:
        with contextlib.suppress(OSError, ValueError):
            target.flush()
    return _lost.get(stream)


def require_output(what_happens: str) -> None:
    """Before a command changes the vehicle: stop if nobody can see its output any more."""
    gone = lost("stdout")
    if gone is not None:
        raise OutputError(
            f"stdout {gone.reason}, so the result could not be shown; "
            f"{what_happens} — run it again with stdout on a terminal, a file or a pipe that "
            "reads to the end"
        )


def exit_code(code: int) -> int:
    """The process's exit code once the command's own code is known: lost output turns a
    success into EX_IOERR (74), with one line on stderr — except a broken pipe, which after the
    work is done only means the reader had read enough."""
    gone = lost("stdout")
    if gone is None or code != 0 or gone.broken_pipe:
        return code
    _say(f"rtlctl: the output was lost (stdout {gone.reason}); the command itself completed "
         "- give stdout a terminal, a file with space or a pipe that reads to the end")
    return int(ExitCode.OUTPUT_ERROR)


def _say(line: str) -> None:
    err = sys.stderr
    if err is None:
        return
    try:
        err.write(line + "\n")
        err.flush()
    except (OSError, ValueError):
        pass
