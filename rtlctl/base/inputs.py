"""Where every input enters rtlctl: files, numbers, digits, nesting, paths — total functions.

A field crew's file or option can be anything (a folder, /dev/zero, a 300-character name, YAML
nested 600 deep, a number of 400 digits, a superscript "²" that passes `str.isdigit()`). Each
reader here either returns a sane value or raises a UsageError (exit 2) whose one line names
the input and the fix — so no parser further in has to guard against Python's own exceptions
(RecursionError, OverflowError, MemoryError, RuntimeError from `~nosuchuser`). Pure and light:
no third-party import at module level, so the CLI can start fast.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rtlctl.base.errors import UsageError

if TYPE_CHECKING:
    import yaml

MAX_FILE_BYTES = 1 << 20  # 1 MiB: a profile, checklist or recording of a long flight is far less
MAX_FILE_TEXT = "1 MiB"
MAX_NESTING = 32  # YAML/JSON: a real checklist is 4 levels deep
MAX_NUMBER_CHARS = 1000  # float() of longer text is still fast, but no one means it
MAX_DURATION_S = 3600.0  # every wait, timeout and delay rtlctl takes from the user
MAX_DISTANCE_M = 100_000.0  # 100 km: further than any vehicle here returns from

_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
_DIGITS = re.compile(r"[0-9]{1,18}", re.ASCII)


# ---------------------------------------------------------------- numbers


def ascii_int(text: str) -> int | None:
    """Non-negative ASCII digits as an int, else None ("²" and "٣" pass isdigit(), not this)."""
    t = text.strip()
    return int(t) if _DIGITS.fullmatch(t) else None


def decimal(text: str) -> float | None:
    """ASCII decimal text ("40", "-2.5", "1e3") as a float, else None; may be ±inf (1e400)."""
    t = text.strip()
    if len(t) > MAX_NUMBER_CHARS or not _DECIMAL.fullmatch(t):
        return None
    return float(t)


def as_number(value: object) -> float | None:
    """An int, float or decimal text as a float, else None; huge ints become ±inf, not errors."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return float(value) if abs(value) < 10**300 else (math.inf if value > 0 else -math.inf)
    if isinstance(value, float):
        return value
    if isinstance(value, str):
        return decimal(value)
    return None


def bounds_text(
    low: float | None, high: float | None, unit: str = "", low_open: bool = False
) -> str:
    u = f" {unit}" if unit else ""
    if low is not None and high is not None:
        return f"{'(' if low_open else '['}{low:g}, {high:g}]{u}"
    if low is not None:
        return f"{'>' if low_open else '≥'} {low:g}{u}"
    if high is not None:
        return f"≤ {high:g}{u}"
    return f"a finite number{u}"


def check_bounds(
    value: float,
    what: str,
    low: float | None = None,
    high: float | None = None,
    *,
    unit: str = "",
    low_open: bool = False,
) -> float:
    """`value` if finite and within [low, high]; a UsageError saying the bounds otherwise."""
    allowed = bounds_text(low, high, unit, low_open)
    if not math.isfinite(value):
        raise UsageError(f"{what} {value!r} is not a finite number; give one in {allowed}")
    too_low = low is not None and (value < low or (low_open and value == low))
    if too_low or (high is not None and value > high):
        raise UsageError(f"{what} {value:g} is out of range; give a number in {allowed}")
    return value


def number_option(
    what: str, low: float | None, high: float | None, unit: str = "", low_open: bool = False
) -> Any:
    """A typer callback: NaN, inf and out-of-range option values are usage errors (exit 2).

    click's FloatRange lets NaN through (every comparison with NaN is false), so the bounds are
    checked here; the message says them.
    """

    def callback(value: float | None) -> float | None:
        if value is None:
            return None
        try:
            return check_bounds(float(value), what, low, high, unit=unit, low_open=low_open)
        except UsageError as exc:
            import typer

            raise typer.BadParameter(
                exc.message.removeprefix(f"{what} "), param_hint=what
            ) from None

    return callback


def given(value: str | None, option: str, example: str) -> str | None:
    """An option's text, None when it was not given — and '' refused: an empty value is a
    mistake (an unset shell variable), never "not given"."""
    if value is not None and not value.strip():
        raise UsageError(f"{option} {value!r}: give a value, e.g. {option} {example}")
    return value


# ---------------------------------------------------------------- files


def user_path(text: str, what: str) -> Path:
    """A path with `~` expanded; `~nosuchuser` is a usage error, not a RuntimeError."""
    if "\0" in text:
        raise UsageError(f"{what} {text!r}: a file name cannot contain NUL; check the path")
    try:
        return Path(text).expanduser()
    except RuntimeError:
        user = text.split("/", 1)[0]
        raise UsageError(
            f"{what} {text}: cannot expand {user} (no such user); write the full path"
        ) from None


def _os_problem(exc: OSError) -> str:
    if exc.errno == errno.ENAMETOOLONG:
        return "the file name is too long"
    if exc.errno == errno.ENOENT:
        return "no such file"
    return exc.strerror or str(exc)


def read_text_file(path: str | Path, what: str, fix: str) -> str:
    """A regular file of at most 1 MiB of UTF-8 text (BOM allowed), or one UsageError line.

    Devices, pipes and folders are refused before reading (`/dev/zero` would read until
    MemoryError, a FIFO would block forever).
    """
    name = os.fspath(path)
    if not name or "\0" in name:
        raise UsageError(f"{what} {name!r}: not a file name; {fix}")
    try:
        st = os.stat(name)
    except OSError as exc:
        raise UsageError(f"{what} {name}: {_os_problem(exc)}; check the path") from None
    except ValueError:
        raise UsageError(f"{what} {name!r}: not a file name; {fix}") from None
    if stat.S_ISDIR(st.st_mode):
        raise UsageError(f"{what} {name} is a directory (a folder); {fix}")
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"{what} {name} is not a regular file (a device or pipe); {fix}")
    if st.st_size > MAX_FILE_BYTES:
        raise UsageError(f"{what} {name} is larger than {MAX_FILE_TEXT}; {fix}")
    try:
        with open(name, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise UsageError(
            f"{what} {name}: cannot read it ({_os_problem(exc)}); check permissions"
        ) from None
    if len(data) > MAX_FILE_BYTES:
        raise UsageError(f"{what} {name} is larger than {MAX_FILE_TEXT}; {fix}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise UsageError(f"{what} {name} is not UTF-8 text; {fix}") from None


# ---------------------------------------------------------------- nesting


def compose_yaml(text: str) -> yaml.Node | None:
    """yaml.compose with a nesting limit: 600 nested '[' is a YAMLError, not a RecursionError.

    Raises yaml.MarkedYAMLError (with problem and problem_mark) like any other syntax error, so
    the callers' existing messages name the line.
    """
    loader = _depth_limited_loader()(text)
    try:
        return loader.get_single_node()  # type: ignore[no-any-return]
    finally:
        loader.dispose()


_LOADER: type | None = None


def _depth_limited_loader() -> type:
    global _LOADER
    if _LOADER is not None:
        return _LOADER
    import yaml

    class DepthLimitedLoader(yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            self.depth += 1
            try:
                if self.depth > MAX_NESTING:
                    mark = self.peek_event().start_mark  # type: ignore[no-untyped-call]
                    raise yaml.MarkedYAMLError(
                        problem=f"nested deeper than {MAX_NESTING} levels", problem_mark=mark
                    )
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

    _LOADER = DepthLimitedLoader
    return _LOADER


def load_yaml(text: str) -> Any:
    """yaml.safe_load with the same nesting limit as compose_yaml (a MarkedYAMLError past it)."""
    import yaml

    return yaml.load(text, Loader=_depth_limited_loader())  # a SafeLoader subclass


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_JSON_BRACKET = re.compile(r"[\[\]{}]")


def json_depth_problem(text: str) -> int | None:
    """The offset where `text` nests deeper than MAX_NESTING, if it does (strings skipped):
    checked before parsing, so nothing that walks the result can hit a RecursionError."""
    depth = 0
    blanked = _JSON_STRING.sub(lambda m: " " * len(m.group()), text)
    for m in _JSON_BRACKET.finditer(blanked):
        depth += 1 if m.group() in "[{" else -1
        if depth > MAX_NESTING:
            return m.start()
    return None


def loads_json(text: str) -> Any:
    """json.loads bounded to MAX_NESTING levels (like the YAML loaders): too deep is a
    JSONDecodeError like every other syntax error, never a RecursionError, for every reader."""
    at = json_depth_problem(text)
    if at is not None:
        raise json.JSONDecodeError(
            f"nested deeper than {MAX_NESTING} levels", text, at
        )
    try:
        return json.loads(text)
    except RecursionError:
        raise json.JSONDecodeError(
            f"nested too deep (keep it under {MAX_NESTING} levels)", text, 0
        ) from None
