"""The MAVLink signing key: where it comes from, and how it never leaks.

A key is 32 bytes, given as 64 hex digits or as a passphrase hashed with SHA-256 (MAVProxy's
`signing setup PASSPHRASE` and Mission Planner do the same, so their keys work here). It comes
from `--signing-key` (visible to anyone running `ps`), RTLCTL_SIGNING_KEY or a key file only its
owner can read. `SigningKey` prints as "<signing key>" everywhere: repr, str, f-strings, JSON
fallbacks — so no log line, record or error message can carry it by accident.

The chosen key is a property of the process's link (every command connects through
vehicle/fleet.py), so the CLI option stores it here (`choose`) and the connection reads it
(`active`) instead of threading it through every flow.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
from dataclasses import dataclass

from rtlctl.base.errors import UsageError

KEY_BYTES = 32
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}", re.ASCII)


class SigningKey:
    """32 secret bytes that refuse to be shown."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if len(secret) != KEY_BYTES:
            raise UsageError("a MAVLink signing key is 32 bytes (64 hex digits) or a passphrase")
        self._secret = bytes(secret)

    @property
    def secret(self) -> bytes:
        return self._secret

    @property
    def is_zero(self) -> bool:
        """The all-zero key: SETUP_SIGNING with it turns signing off."""
        return not any(self._secret)

    def __repr__(self) -> str:
        return "<signing key>"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and other._secret == self._secret

    def __hash__(self) -> int:
        return hash(self._secret)


def key_from_text(text: str) -> SigningKey:
    """64 hex digits are the key itself; anything else is a passphrase (SHA-256, as MAVProxy)."""
    text = text.strip()
    if not text:
        raise UsageError(
            "the signing key is empty: give 64 hex digits or a passphrase "
            "(RTLCTL_SIGNING_KEY or --signing-key-file)"
        )
    if _HEX_KEY.fullmatch(text):
        return SigningKey(bytes.fromhex(text))
    return SigningKey(hashlib.sha256(text.encode("utf-8")).digest())


def key_from_file(path: str) -> SigningKey:
    """The key in `path` (first line), refused when anyone but its owner may read it."""
    if not path or "\0" in path:
        raise UsageError(f"--signing-key-file {path!r}: not a file name; give the key file")
    try:
        st = os.stat(path)
    except OSError as exc:
        raise UsageError(
            f"--signing-key-file {path}: {exc.strerror or exc}; give the file holding the key"
        ) from None
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"--signing-key-file {path} is not a regular file; give the key file")
    if st.st_mode & 0o077:
        raise UsageError(
            f"--signing-key-file {path} may be read by other users (mode "
            f"{stat.S_IMODE(st.st_mode):o}): make it yours alone with `chmod 600 {path}`"
        )
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read(4096)
    except (OSError, UnicodeDecodeError) as exc:
        problem = exc.strerror if isinstance(exc, OSError) else "not text"
        raise UsageError(f"--signing-key-file {path}: {problem}; give the key file") from None
    lines = text.splitlines()
    return key_from_text(lines[0] if lines else "")


@dataclass
class _Choice:
    text: str | None = None
    file: str | None = None


_choice = _Choice()


def choose_text(text: str | None) -> None:
    """Record --signing-key / RTLCTL_SIGNING_KEY (its option callback runs on every invocation,
    with None when absent, so one in-process run never inherits another's key)."""
    _choice.text = text or None


def choose_file(path: str | None) -> None:
    """Record --signing-key-file, as choose_text."""
    _choice.file = path or None


def forget() -> None:
    """The command is over: its key must not outlive it (an in-process run, a test)."""
    _choice.text = None
    _choice.file = None


def active() -> SigningKey | None:
    """The key this process signs with, or None; raises UsageError for a bad key or file."""
    if _choice.text and _choice.file:
        raise UsageError(
            "both a signing key (--signing-key or RTLCTL_SIGNING_KEY) and --signing-key-file "
            "were given: pass one"
        )
    if _choice.file:
        return key_from_file(_choice.file)
    if _choice.text is not None:
        return key_from_text(_choice.text)
    return None
