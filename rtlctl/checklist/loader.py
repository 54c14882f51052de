"""Reading a checklist file: YAML → validated `Checklist`, or one line naming line and field.

A crew edits these files at the field; a typo must stop the run before anything touches the
vehicle, and the message must say where (file, line, step, field) and what is accepted. YAML is
composed to nodes (not loaded to dicts) so every value keeps its line.
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import (
    MAX_DISTANCE_M,
    MAX_DURATION_S,
    as_number,
    compose_yaml,
    read_text_file,
    user_path,
)
from rtlctl.base.snapshot import FlightMode
from rtlctl.checklist.model import (
    STEP_TYPES,
    ArmedStep,
    BatteryStep,
    Checklist,
    ConditionStep,
    GpsFix,
    GpsStep,
    HomeStep,
    LinkStep,
    ModeStep,
    ParamsStep,
    ReturnAltitudeStep,
    ReturnAvailableStep,
    Step,
)
from rtlctl.core.destination import DestinationKind
from rtlctl.core.returnlogic import PX4_RULES, Rule

TOP_KEYS = ("name", "description", "stop_on_fail", "steps")
MODE_ALIASES: dict[str, FlightMode] = {
    "manual": FlightMode.MANUAL,
    "altctl": FlightMode.ALTCTL,
    "altitude": FlightMode.ALTCTL,
    "posctl": FlightMode.POSCTL,
    "position": FlightMode.POSCTL,
    "takeoff": FlightMode.TAKEOFF,
    "hold": FlightMode.HOLD,
    "loiter": FlightMode.HOLD,
    "mission": FlightMode.MISSION,
    "return": FlightMode.RETURN,
    "rtl": FlightMode.RETURN,
    "land": FlightMode.LAND,
    "offboard": FlightMode.OFFBOARD,
}


class ChecklistError(UsageError):
    """A bad checklist file (exit 2)."""


@dataclass(frozen=True)
class _Where:
    """Where a value sits, for messages: file, line, step number and type, field."""

    label: str
    line: int
    step: str = ""  # "step 3 (gps)"
    field: str = ""

    def fail(self, problem: str) -> ChecklistError:
        parts = [f"{self.label} line {self.line}"]
        if self.step:
            parts.append(self.step)
        if self.field:
            parts.append(f"field '{self.field}'")
        return ChecklistError(": ".join([", ".join(parts), problem]))


def _line(node: yaml.Node) -> int:
    return int(node.start_mark.line) + 1


def _scalar(node: yaml.Node) -> Any:
    """The Python value of a scalar node by its resolved tag (int, float, bool, null, str)."""
    if not isinstance(node, yaml.ScalarNode):
        return node
    tag = node.tag.rsplit(":", 1)[-1]
    text = node.value
    if tag == "null":
        return None
    if tag == "bool":
        return text.lower() in ("true", "yes", "on", "y")
    if tag == "int":
        if len(text) > 400:  # int() of thousands of digits is slow; as_number() says too large
            return text
        try:
            return int(text.replace("_", ""), 0)
        except ValueError:
            return text
    if tag == "float":
        try:
            return float(text.replace("_", ""))
        except ValueError:
            return text
    return text


def _kind(node: yaml.Node) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    value = _scalar(node)
    if value is None:
        return "empty"
    if isinstance(value, bool):
        return f"{value!r} (a boolean)"
    shown = repr(value)
    return shown if len(shown) <= 40 else shown[:37] + "…"


# ------------------------------------------------------------------ field parsers


def _number(
    *, low: float | None = None, high: float | None = None, low_open: bool = False
) -> Callable[[yaml.Node, _Where], float]:
    def parse(node: yaml.Node, where: _Where) -> float:
        value = _scalar(node)
        x = as_number(value) if isinstance(node, yaml.ScalarNode) else None
        if x is None:
            raise where.fail(f"expected a number, got {_kind(node)}")
        if math.isinf(x):
            limit = f"≤ {high:g}" if high is not None else "a finite number"
            raise where.fail(f"{_kind(node)} is too large; it must be {limit}")
        if math.isnan(x):
            raise where.fail(f"expected a finite number, got {_kind(node)}")
        if low is not None and (x < low or (low_open and x == low)):
            raise where.fail(f"{x:g} is too small; it must be {'>' if low_open else '≥'} {low:g}")
        if high is not None and x > high:
            raise where.fail(f"{x:g} is too large; it must be ≤ {high:g}")
        return x

    return parse


def _whole(low: int = 0, high: int = 1000) -> Callable[[yaml.Node, _Where], int]:
    def parse(node: yaml.Node, where: _Where) -> int:
        value = _scalar(node)
        if isinstance(value, bool) or not isinstance(value, int):
            raise where.fail(f"expected a whole number, got {_kind(node)}")
        if value < low:
            raise where.fail(f"{value} is too small; it must be ≥ {low}")
        if value > high:
            raise where.fail(f"{_kind(node)} is too large; it must be ≤ {high}")
        return value

    return parse


def _bool(node: yaml.Node, where: _Where) -> bool:
    value = _scalar(node)
    if not isinstance(value, bool):
        raise where.fail(f"expected true or false, got {_kind(node)}")
    return value


def _text(node: yaml.Node, where: _Where) -> str:
    value = _scalar(node)
    if not isinstance(node, yaml.ScalarNode) or value is None or not str(value).strip():
        raise where.fail(f"expected text, got {_kind(node)}")
    return str(value)


def _fix(node: yaml.Node, where: _Where) -> GpsFix:
    value = _scalar(node)
    text = str(value).strip().lower() if isinstance(node, yaml.ScalarNode) else ""
    try:
        return GpsFix(text)
    except ValueError:
        raise where.fail(f"{_kind(node)} is not a fix type; use 2d, 3d or rtk") from None


def _mode(node: yaml.Node, where: _Where) -> FlightMode:
    text = str(_scalar(node)).strip() if isinstance(node, yaml.ScalarNode) else ""
    mode = MODE_ALIASES.get(text.lower())
    if mode is None:
        names = ", ".join(sorted({m.value for m in MODE_ALIASES.values()}))
        raise where.fail(f"{_kind(node)} is not a flight mode; use one of {names}")
    return mode


def _modes(node: yaml.Node, where: _Where) -> tuple[FlightMode, ...]:
    if isinstance(node, yaml.SequenceNode):
        if not node.value:
            raise where.fail("the list of modes is empty; give at least one")
        return tuple(
            _mode(item, _Where(where.label, _line(item), where.step, where.field))
            for item in node.value
        )
    return (_mode(node, where),)


def _rule(node: yaml.Node, where: _Where) -> Rule:
    text = str(_scalar(node)).strip().lower() if isinstance(node, yaml.ScalarNode) else ""
    try:
        rule = Rule(text)
        if rule not in PX4_RULES:
            raise ValueError(text)
        return rule
    except ValueError:
        names = ", ".join(r.value for r in PX4_RULES)
        raise where.fail(f"{_kind(node)} is not a rule; use one of {names}") from None


def _destination_kind(node: yaml.Node, where: _Where) -> DestinationKind:
    text = str(_scalar(node)).strip().lower() if isinstance(node, yaml.ScalarNode) else ""
    try:
        return DestinationKind(text)
    except ValueError:
        names = ", ".join(k.value for k in DestinationKind)
        raise where.fail(f"{_kind(node)} is not a destination; use one of {names}") from None


def _offset(node: yaml.Node, where: _Where) -> tuple[float, float, float]:
    """`[150, 0, 20]` or "150,0,20": north, east, up in metres from home."""
    items: list[Any]
    if isinstance(node, yaml.SequenceNode):
        items = [_scalar(n) for n in node.value]
    elif isinstance(node, yaml.ScalarNode) and isinstance(_scalar(node), str):
        items = [p.strip() for p in str(node.value).split(",")]
    else:
        items = []
    numbers = [as_number(v) for v in items]
    if len(numbers) != 3 or any(v is None for v in numbers):
        raise where.fail(
            f"expected [NORTH, EAST, UP] in metres from home, e.g. [150, 0, 20]; got {_kind(node)}"
        )
    north, east, up = (float(v) for v in numbers if v is not None)
    limit = MAX_DISTANCE_M
    if not all(math.isfinite(v) and abs(v) <= limit for v in (north, east, up)) or up < 0:
        raise where.fail(
            f"NORTH and EAST must be within ±{limit:g} m and UP in [0, {limit:g}] m above home"
        )
    return north, east, up


@dataclass(frozen=True)
class _Field:
    parse: Callable[[yaml.Node, _Where], Any]
    required: bool = False
    attr: str | None = None  # dataclass attribute when it differs from the YAML key


_PERCENT = _number(low=0, high=100)
_METRES = _number(low=0, high=MAX_DISTANCE_M)
_SECONDS = _number(low=0, high=MAX_DURATION_S)
_SECONDS_POS = _number(low=0, low_open=True, high=MAX_DURATION_S)

FIELDS: dict[str, dict[str, _Field]] = {
    "gps": {
        "min_fix": _Field(_fix),
        "min_satellites": _Field(_whole(0, 100)),
        "max_hdop": _Field(_number(low=0, low_open=True, high=100)),
    },
    "home": {"set": _Field(_bool), "max_distance_m": _Field(_METRES)},
    "battery": {
        "min_percent": _Field(_PERCENT),
        "min_voltage_v": _Field(_number(low=0, high=1000)),
    },
    "params": {"profile": _Field(_text, required=True), "apply": _Field(_bool)},
    "return_altitude": {
        "min_m": _Field(_METRES),
        "max_m": _Field(_METRES),
        "rule": _Field(_rule),
        "from": _Field(_offset, attr="start_offset"),
    },
    "return_available": {"allow_fallback": _Field(_bool)},
    "destination": {
        "expect": _Field(_destination_kind),
        "rule": _Field(_rule),
        "from": _Field(_offset, attr="start_offset"),
    },
    "terrain_clearance": {
        "margin_m": _Field(_METRES),
        "rule": _Field(_rule),
        "from": _Field(_offset, attr="start_offset"),
    },
    "link": {"max_heartbeat_age_s": _Field(_SECONDS_POS), "max_loss_percent": _Field(_PERCENT)},
    "mode": {"expected": _Field(_modes, required=True)},
    "armed": {"expected": _Field(_bool, required=True)},
    "confirm": {"question": _Field(_text, required=True)},
    "wait": {
        "seconds": _Field(_SECONDS),
        "until": _Field(lambda n, w: n),  # parsed by _wait
        "timeout_s": _Field(_SECONDS_POS),
        "poll_s": _Field(_SECONDS_POS),
    },
}

# `mode: POSCTL`, `armed: false`, `wait: 5`, `params: FILE`, `confirm: "Props clear?"`.
SHORTHAND: dict[str, str] = {
    "gps": "min_fix",
    "home": "set",
    "params": "profile",
    "mode": "expected",
    "armed": "expected",
    "confirm": "question",
    "wait": "seconds",
    "return_available": "allow_fallback",
    "destination": "expect",
    "terrain_clearance": "margin_m",
}

# At least one of these must be given (a step that checks nothing would always pass).
NEEDS_ONE: dict[str, tuple[str, ...]] = {
    "battery": ("min_percent", "min_voltage_v"),
    "link": ("max_heartbeat_age_s", "max_loss_percent"),
    "return_altitude": ("min_m", "max_m"),
}

CONDITION_TYPES = (
    "gps",
    "home",
    "battery",
    "link",
    "mode",
    "armed",
    "return_altitude",
    "return_available",
)


def _suggest(word: str, options: tuple[str, ...] | list[str]) -> str:
    match = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{match[0]}'?)" if match else ""


def _mapping_items(node: yaml.MappingNode, where: _Where) -> list[tuple[str, yaml.Node, int]]:
    """Keys as text with their value nodes and lines; duplicate keys are errors."""
    seen: dict[str, int] = {}
    items: list[tuple[str, yaml.Node, int]] = []
    for key_node, value_node in node.value:
        line = _line(key_node)
        if not isinstance(key_node, yaml.ScalarNode):
            raise _Where(where.label, line, where.step).fail("a key must be plain text")
        key = str(key_node.value)
        if key in seen:
            raise _Where(where.label, line, where.step, key).fail(
                f"given twice (also on line {seen[key]}); keep one"
            )
        seen[key] = line
        items.append((key, value_node, line))
    return items


def _options(kind: str, node: yaml.Node, where: _Where) -> dict[str, Any]:
    """The options of one step (mapping, shorthand scalar, or empty) → attribute values."""
    fields = FIELDS[kind]
    values: dict[str, Any] = {}
    if isinstance(node, yaml.MappingNode):
        for key, value_node, line in _mapping_items(node, where):
            if key not in fields:
                allowed = ", ".join(fields)
                raise _Where(where.label, line, where.step, key).fail(
                    f"not a field of {kind}{_suggest(key, list(fields))}; allowed: {allowed}"
                )
            spec = fields[key]
            values[spec.attr or key] = spec.parse(
                value_node, _Where(where.label, _line(value_node), where.step, key)
            )
    elif isinstance(node, yaml.ScalarNode) and _scalar(node) is None:
        pass
    elif kind in SHORTHAND and not isinstance(node, yaml.MappingNode):
        key = SHORTHAND[kind]
        if kind == "mode" or isinstance(node, yaml.ScalarNode):
            values[key] = fields[key].parse(node, _Where(where.label, _line(node), where.step, key))
        else:
            raise where.fail(f"expected a mapping of options or a single value, got {_kind(node)}")
    else:
        allowed = ", ".join(fields)
        raise where.fail(f"expected a mapping of options ({allowed}), got {_kind(node)}")
    for key, spec in fields.items():
        if spec.required and (spec.attr or key) not in values:
            raise _Where(where.label, where.line, where.step, key).fail(
                f"required for {kind}; add it"
            )
    if kind in NEEDS_ONE and not any(k in values for k in NEEDS_ONE[kind]):
        names = " or ".join(NEEDS_ONE[kind])
        raise where.fail(f"{kind} checks nothing; give {names}")
    return values


def _build(kind: str, values: dict[str, Any], line: int, label: str, where: _Where) -> Step:
    cls = STEP_TYPES[kind]
    if kind == "gps" and not values:
        values = {"min_fix": GpsFix.FIX_3D}
    if kind == "return_altitude":
        lo, hi = values.get("min_m"), values.get("max_m")
        if lo is not None and hi is not None and lo > hi:
            raise _Where(where.label, line, where.step, "min_m").fail(
                f"min_m {lo:g} is above max_m {hi:g}; swap them"
            )
    step: Step = cls(line=line, label=label, **values)
    return step


def _wait(values: dict[str, Any], where: _Where) -> dict[str, Any]:
    until_node = values.pop("until", None)
    has_seconds = "seconds" in values
    if until_node is None and not has_seconds:
        raise where.fail("wait needs seconds (wait: 5) or until: {CONDITION} with timeout_s")
    if until_node is not None and has_seconds:
        raise where.fail("give either seconds or until, not both")
    if until_node is None:
        if "timeout_s" in values:
            raise _Where(where.label, where.line, where.step, "timeout_s").fail(
                "timeout_s only applies with until; remove it or add until"
            )
        return values
    uw = _Where(where.label, _line(until_node), where.step, "until")
    if not isinstance(until_node, yaml.MappingNode) or len(until_node.value) != 1:
        raise uw.fail(
            "expected one condition, e.g. until: {gps: {min_satellites: 10}}; "
            f"conditions: {', '.join(CONDITION_TYPES)}"
        )
    ((key, cond_node, line),) = _mapping_items(until_node, uw)
    if key not in CONDITION_TYPES:
        raise _Where(where.label, line, where.step, "until").fail(
            f"'{key}' cannot be waited for{_suggest(key, CONDITION_TYPES)}; "
            f"use one of {', '.join(CONDITION_TYPES)}"
        )
    cw = _Where(where.label, line, f"{where.step} until {key}")
    cond = _build(key, _options(key, cond_node, cw), line, key, cw)
    assert isinstance(
        cond,
        GpsStep
        | HomeStep
        | BatteryStep
        | LinkStep
        | ModeStep
        | ArmedStep
        | ReturnAltitudeStep
        | ReturnAvailableStep,
    )
    condition: ConditionStep = cond
    values["until"] = condition
    return values


def _step(node: yaml.Node, index: int, label: str, base_dir: Path) -> Step:
    line = _line(node)
    where = _Where(label, line, f"step {index}")
    if not isinstance(node, yaml.MappingNode):
        if isinstance(node, yaml.ScalarNode) and str(node.value) in STEP_TYPES:
            # `- return_available` with no options
            kind = str(node.value)
            sw = _Where(label, line, f"step {index} ({kind})")
            return _finish(
                kind,
                _options(kind, yaml.ScalarNode("tag:yaml.org,2002:null", ""), sw),
                line,
                "",
                sw,
                base_dir,
            )
        raise where.fail(
            f"expected a step such as '- gps: {{min_fix: 3d}}', got {_kind(node)}; "
            f"step types: {', '.join(STEP_TYPES)}"
        )
    items = _mapping_items(node, where)
    kinds = [(k, v, ln) for k, v, ln in items if k != "name"]
    names = [(v, ln) for k, v, ln in items if k == "name"]
    if not kinds:
        raise where.fail(f"no step type; use one of {', '.join(STEP_TYPES)}")
    kind, options_node, kline = kinds[0]
    if kind not in STEP_TYPES:
        raise _Where(label, kline, f"step {index}").fail(
            f"unknown step type '{kind}'{_suggest(kind, list(STEP_TYPES))}; "
            f"use one of {', '.join(STEP_TYPES)}"
        )
    if len(kinds) > 1:
        other, _, oline = kinds[1]
        raise _Where(label, oline, f"step {index} ({kind})", other).fail(
            "one step per list item; start a new '- ' item for it"
            if other in STEP_TYPES
            else f"not part of a {kind} step; its options go under '{kind}:' (indent them)"
        )
    step_label = ""
    if names:
        step_label = _text(names[0][0], _Where(label, names[0][1], f"step {index}", "name"))
    sw = _Where(label, kline, f"step {index} ({kind})")
    return _finish(kind, _options(kind, options_node, sw), kline, step_label, sw, base_dir)


def _finish(
    kind: str, values: dict[str, Any], line: int, step_label: str, where: _Where, base_dir: Path
) -> Step:
    if kind == "wait":
        values = _wait(values, where)
    if kind == "params":
        values["profile"] = _profile_path(str(values["profile"]), base_dir, where)
    return _build(kind, values, line, step_label, where)


def _profile_path(text: str, base_dir: Path, where: _Where) -> Path:
    """Relative profile paths are relative to the checklist's folder (so examples run anywhere)."""
    fw = _Where(where.label, where.line, where.step, "profile")
    try:
        path = user_path(text, "profile")
    except UsageError as exc:
        raise fw.fail(exc.message) from None
    if not path.is_absolute():
        path = base_dir / path
    path = Path(os.path.normpath(path))  # messages: profiles/x, not checklists/../profiles/x
    from rtlctl.params.formats import read_profile
    from rtlctl.params.validate import validate_offline

    try:
        profile = read_profile(str(path))
    except UsageError as exc:
        raise fw.fail(f"{exc.message} (a relative path is from the checklist's folder)") from None
    try:
        validate_offline(profile.settings())
    except UsageError as exc:
        raise fw.fail(f"the profile is not valid: {exc.message}") from None
    return path


def _syntax_error(label: str, exc: yaml.YAMLError) -> ChecklistError:
    """Name where the construct began (context) and where it broke (problem)."""
    problem_mark = getattr(exc, "problem_mark", None)
    context_mark = getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or "malformed YAML"
    context = getattr(exc, "context", None)
    mark = context_mark or problem_mark
    if mark is None:
        return ChecklistError(f"{label}: YAML syntax error ({problem}); fix the YAML")
    where = f"{label} line {mark.line + 1}, column {mark.column + 1}"
    detail = f"{context}, {problem}" if context else problem
    if (
        context_mark is not None
        and problem_mark is not None
        and (problem_mark.line != context_mark.line)
    ):
        detail += f" (at line {problem_mark.line + 1}, column {problem_mark.column + 1})"
    fix = (
        "indent with spaces, not tabs"
        if "'\\t'" in str(problem)
        else "fix the indentation or quoting there"
    )
    return ChecklistError(f"{where}: YAML syntax error: {detail}; {fix}")


def parse_checklist(text: str, path: Path) -> Checklist:
    label = path.name
    try:
        root = compose_yaml(text)
    except yaml.YAMLError as exc:
        raise _syntax_error(label, exc) from None
    if root is None:
        raise ChecklistError(f"{label}: the file is empty; give name: and steps:")
    top = _Where(label, _line(root))
    if not isinstance(root, yaml.MappingNode):
        raise top.fail("expected a mapping with name: and steps: at the top")
    name = path.stem
    description = ""
    stop_on_fail = False
    steps_node: yaml.Node | None = None
    for key, node, line in _mapping_items(root, top):
        kw = _Where(label, line, "", key)
        if key not in TOP_KEYS:
            raise kw.fail(
                f"unknown key{_suggest(key, TOP_KEYS)}; allowed at the top: {', '.join(TOP_KEYS)}"
            )
        if key == "name":
            name = _text(node, kw)
        elif key == "description":
            description = _text(node, kw)
        elif key == "stop_on_fail":
            stop_on_fail = _bool(node, kw)
        else:
            steps_node = node
    if steps_node is None:
        raise top.fail("no steps: list; add steps (see examples/checklists/)")
    if not isinstance(steps_node, yaml.SequenceNode) or not steps_node.value:
        raise _Where(label, _line(steps_node), "", "steps").fail(
            "expected a non-empty list of steps ('- gps: ...')"
        )
    base_dir = path.parent
    steps = tuple(_step(n, i + 1, label, base_dir) for i, n in enumerate(steps_node.value))
    profiles = tuple(s.profile for s in steps if isinstance(s, ParamsStep))
    return Checklist(name, path, steps, stop_on_fail, description, profiles)


def load_checklist(path: str | Path) -> Checklist:
    p = Path(path)
    try:
        text = read_text_file(p, "checklist", "give a UTF-8 YAML checklist file")
    except UsageError as exc:
        raise ChecklistError(exc.message) from None
    return parse_checklist(text, p)


__all__ = ["ChecklistError", "load_checklist", "parse_checklist"]
