"""Keeps MAVSDK's own log off the user's terminal.

MAVSDK 4 writes every line (Debug level, colour codes) to stderr from its own threads, which would
bury rtlctl's one-line messages (mavsdk4-notes.md pitfall 6). MAVSDK allows one log callback per
process, so it is installed once; the last lines are kept for `--verbose`-style debugging and can
be echoed to stderr with RTLCTL_MAVSDK_LOG=1.
"""

from __future__ import annotations

import collections
import contextlib
import os
import sys
import threading

import mavsdk

_LOCK = threading.Lock()
_INSTALLED = False
_RECENT: collections.deque[str] = collections.deque(maxlen=500)
_echo = os.environ.get("RTLCTL_MAVSDK_LOG", "") not in ("", "0")


def _on_line(level: mavsdk.LogLevel, message: str, file: str | None, line: int) -> bool:
    # Runs on MAVSDK threads: never raise, never block.
    text = f"[{level.name}] {message}"
    _RECENT.append(text)
    if _echo:
        with contextlib.suppress(Exception):
            sys.stderr.write(f"mavsdk: {text}\n")
    return True  # swallow MAVSDK's own stderr output


def install() -> None:
    """Idempotent: first call in the process subscribes, later calls do nothing."""
    global _INSTALLED
    with _LOCK:
        if _INSTALLED:
            return
        mavsdk.log_subscribe(_on_line)
        _INSTALLED = True


def set_echo(enabled: bool) -> None:
    """Echo MAVSDK's lines to stderr (a debug aid; off by default)."""
    global _echo
    _echo = enabled


def recent_lines() -> list[str]:
    """The last MAVSDK log lines, oldest first, for bug reports."""
    return list(_RECENT)
