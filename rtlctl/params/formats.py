"""Parameter files: rtlctl's YAML profile, QGroundControl .params, MAVProxy / Mission Planner.

Reading keeps every value as the text the user wrote, with its line, so validation can name the
exact line and value that is wrong. Writing goes to a temporary file that replaces the target in
one step: a crash or a full disk never leaves a half-written profile behind.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import ascii_int, compose_yaml, read_text_file
from rtlctl.base.paramcodec import ParamType
from rtlctl.core.settings import Setting, Value
from rtlctl.params.validate import format_value, validate_offline

Format = Literal["yaml", "qgc", "mavproxy", "missionplanner"]
FORMATS: tuple[Format, ...] = ("yaml", "qgc", "mavproxy", "missionplanner")
PROFILE_TAG = "rtlctl-profile/1"
VEHICLE_TYPES = ("mc", "fw", "vtol")

# MAV_PARAM_TYPE numbers used in QGC files; PX4 only has these two.
QGC_TYPES: dict[int, ParamType] = {6: ParamType.INT32, 9: ParamType.FLOAT}
QGC_TYPE_OF: dict[ParamType, int] = {v: k for k, v in QGC_TYPES.items()}
# ArduPilot's narrower integers (QGC writes their MAV_PARAM_TYPE): INT8 2, INT16 4
_QGC_NARROW_INTS = {2: 8, 4: 16}
_QGC_INT_TYPE_OF_BITS = {8: 2, 16: 4, 32: 6}
_YAML_KEYS = ("format", "vehicle", "description", "params", "px4", "ardupilot")
# YAML sections that apply only on one autopilot family (`params:` applies on every one)
_SECTION_FAMILY = {"px4": "PX4", "ardupilot": "ArduPilot"}


@dataclass(frozen=True)
class ProfileEntry:
    name: str
    raw: object
    line: int  # 1-based
    declared_type: ParamType | None = None
    autopilot: str | None = None  # "PX4"/"ArduPilot": from that YAML section only; None: all


@dataclass(frozen=True)
class Profile:
    path: str
    format: Format
    entries: tuple[ProfileEntry, ...]
    vehicle: str | None = None  # YAML profiles may say which airframe they are for
    description: str | None = None
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def raw_settings(self, autopilot: str | None = None) -> list[Setting]:
        """The entries for one family (None: all), names and values as written."""
        label = os.path.basename(self.path)
        return [
            Setting(e.name, e.raw, f"{label} line {e.line}", e.declared_type)
            for e in self.entries
            if autopilot is None or e.autopilot in (None, autopilot)
        ]

    def settings(self, autopilot: str | None = "PX4",
                 release: tuple[int, int] | None = None) -> list[Setting]:
        """The settings for one autopilot family, neutral keys translated to its parameters
        (`release` picks between renamed ones); `autopilot=None`: every entry as written."""
        raw = self.raw_settings(autopilot)
        if autopilot is None:
            return raw
        from rtlctl.core.autopilots import autopilot_for
        from rtlctl.core.autopilots.neutral import native_settings

        family = autopilot_for(autopilot)
        if family is None:
            return raw
        release_label = f"{family.family} {release[0]}.{release[1]}" if release else family.family
        return native_settings(raw, family, release_label, release)


@dataclass(frozen=True)
class ExportRow:
    name: str
    type: ParamType
    value: Value
    unit: str = ""
    description: str = ""
    int_bits: int = 32


def detect_format(path: str, text: str) -> Format:
    suffix = Path(path).suffix.lower()
    if suffix in (".yaml", ".yml"):
        return "yaml"
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split("\t") if "\t" in stripped else stripped.split()
        if len(fields) >= 3 and None not in (ascii_int(fields[0]), ascii_int(fields[1])):
            return "qgc"  # sysid, compid first; a wrong field count is reported by the parser
        if suffix == ".params" and "\t" in stripped:
            return "qgc"
        if stripped.split(":")[0].strip() in _YAML_KEYS and ":" in stripped:
            return "yaml"
        return "mavproxy"
    return "qgc" if suffix == ".params" else "mavproxy"


def read_profile(path: str) -> Profile:
    """Read and parse a parameter file; every problem is a UsageError naming file and line."""
    label = os.path.basename(path) or path
    text = read_text_file(path, "profile", "give a .yaml, .params or .parm file")
    fmt = detect_format(path, text)
    if fmt == "yaml":
        profile = parse_yaml(text, path)
    elif fmt == "qgc":
        profile = parse_qgc(text, path)
    else:
        profile = parse_mavproxy(text, path)
    if not profile.entries:
        raise UsageError(f"{label}: no parameters in the file; add at least one")
    return profile


# ---------------------------------------------------------------- YAML


def profile_values(path: str) -> tuple[dict[str, float], str | None]:
    """A profile file's values by PX4 name, validated as set-params validates them, and the
    vehicle type it names: what `plan`, `plot` and the checklist read from a profile."""
    profile = read_profile(path)
    targets = validate_offline(profile.settings())
    return {t.name: float(t.value) for t in targets}, profile.vehicle


def parse_yaml(text: str, path: str = "profile.yaml") -> Profile:
    label = os.path.basename(path)
    try:
        root = compose_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "malformed YAML"
        raise UsageError(f"{label}{where}: {problem}; fix the YAML syntax") from None
    if root is None:
        return Profile(path, "yaml", ())
    if not isinstance(root, yaml.MappingNode):
        raise UsageError(
            f"{label}: expected a mapping with a 'params:' section (see examples/profiles/)"
        )
    vehicle: str | None = None
    description: str | None = None
    params_node: yaml.Node | None = None
    sections: list[tuple[str, yaml.Node]] = []
    seen: set[str] = set()
    for key_node, value_node in root.value:
        key = str(key_node.value)
        line = key_node.start_mark.line + 1
        if key in seen:
            raise UsageError(f"{label} line {line}: '{key}' appears twice; give it once")
        seen.add(key)
        if key not in _YAML_KEYS:
            raise UsageError(
                f"{label} line {line}: unknown key '{key}'; allowed: {', '.join(_YAML_KEYS)} "
                "(parameters go under 'params:')"
            )
        if key == "params":
            params_node = value_node
        elif key in _SECTION_FAMILY:
            sections.append((key, value_node))
        elif key == "vehicle":
            vehicle = str(value_node.value).strip().lower()
            if vehicle not in VEHICLE_TYPES:
                raise UsageError(
                    f"{label} line {line}: vehicle '{value_node.value}' is not one of "
                    f"{', '.join(VEHICLE_TYPES)}"
                )
        elif key == "description":
            description = str(value_node.value)
        elif key == "format" and str(value_node.value) != PROFILE_TAG:
            raise UsageError(
                f"{label} line {line}: format '{value_node.value}' is not {PROFILE_TAG}; "
                "this rtlctl reads only that"
            )
    if params_node is None:
        raise UsageError(f"{label}: no 'params:' section; put the parameters under 'params:'")
    entries: list[ProfileEntry] = []
    names: dict[str, int] = {}
    for section, node in [("params", params_node), *sections]:
        entries.extend(_yaml_section(node, section, label, names))
    return Profile(path, "yaml", tuple(entries), vehicle, description)


def _yaml_section(
    node: yaml.Node, section: str, label: str, names: dict[str, int]
) -> list[ProfileEntry]:
    """NAME: VALUE lines of one section (`params:` for every autopilot, `px4:`/`ardupilot:`
    for one); a name given twice in any sections is an error."""
    if isinstance(node, yaml.ScalarNode) and node.tag.endswith(":null"):
        return []
    if not isinstance(node, yaml.MappingNode):
        line = node.start_mark.line + 1
        raise UsageError(
            f"{label} line {line}: '{section}:' must be a mapping of NAME: VALUE lines"
        )
    autopilot = _SECTION_FAMILY.get(section)
    entries: list[ProfileEntry] = []
    for key_node, value_node in node.value:
        line = key_node.start_mark.line + 1
        if not isinstance(key_node, yaml.ScalarNode):
            raise UsageError(f"{label} line {line}: a parameter name must be plain text")
        name = str(key_node.value)
        if name in names:
            raise UsageError(
                f"{label} line {line}: {name} is also set on line {names[name]}; give it once"
            )
        names[name] = line
        if not isinstance(value_node, yaml.ScalarNode):
            raise UsageError(f"{label} line {line}: {name} must be a single number")
        raw: object
        tag = value_node.tag
        if tag.endswith(":null"):
            raw = None
        elif tag.endswith(":bool"):
            raw = value_node.value.lower() in ("true", "yes", "on", "y")
        else:
            raw = value_node.value
        entries.append(ProfileEntry(name, raw, line, autopilot=autopilot))
    return entries


def dump_yaml(rows: Sequence[ExportRow], *, header: str, vehicle: str | None) -> str:
    lines = [f"# {header}", f"format: {PROFILE_TAG}"]
    if vehicle in VEHICLE_TYPES:
        lines.append(f"vehicle: {vehicle}")
    lines.append("params:")
    width = max((len(r.name) for r in rows), default=0) + 1
    for r in rows:
        value = format_value(r.type, r.value)
        note = "  ".join(x for x in (r.unit, _one_line(r.description)) if x)
        comment = f"  # {note}" if note else ""
        lines.append(f"  {(r.name + ':').ljust(width)} {value.ljust(8)}{comment}".rstrip())
    return "\n".join(lines) + "\n"


def _one_line(text: str) -> str:
    return " ".join(text.split())


# ---------------------------------------------------------------- QGroundControl


def parse_qgc(text: str, path: str = "profile.params") -> Profile:
    label = os.path.basename(path)
    entries: list[ProfileEntry] = []
    names: dict[str, int] = {}
    warnings: list[str] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split("\t") if "\t" in stripped else stripped.split()
        fields = [f.strip() for f in fields]
        if len(fields) != 5:
            raise UsageError(
                f"{label} line {number}: expected 5 tab-separated fields (sysid, compid, "
                f"name, value, type), got {len(fields)}"
            )
        sysid, compid, name, value, type_text = fields
        compid_n, type_n = ascii_int(compid), ascii_int(type_text)
        if ascii_int(sysid) is None or compid_n is None:
            raise UsageError(
                f"{label} line {number}: sysid and compid must be numbers, got "
                f"{sysid!r} and {compid!r}"
            )
        if type_n is None or (type_n not in QGC_TYPES and type_n not in _QGC_NARROW_INTS):
            raise UsageError(
                f"{label} line {number}: {name} type {type_text!r} is not a parameter type "
                "rtlctl knows; use 9 (FLOAT), 6 (INT32), 4 (INT16) or 2 (INT8)"
            )
        if compid_n != 1:
            warnings.append(
                f"{label} line {number}: {name} is for component {compid}, not the autopilot "
                "(1); skipped"
            )
            continue
        if name in names:
            raise UsageError(
                f"{label} line {number}: {name} is also set on line {names[name]}; give it once"
            )
        names[name] = number
        declared = QGC_TYPES.get(type_n, ParamType.INT32)
        entries.append(ProfileEntry(name, value, number, declared))
    return Profile(path, "qgc", tuple(entries), warnings=tuple(warnings))


def _qgc_type(r: ExportRow) -> int:
    if r.type is ParamType.INT32:
        return _QGC_INT_TYPE_OF_BITS.get(r.int_bits, 6)
    return QGC_TYPE_OF[r.type]


def dump_qgc(rows: Sequence[ExportRow], *, header: str, sysid: int = 1) -> str:
    lines = [
        f"# {header}",
        "#",
        "# Vehicle-Id Component-Id Name Value Type",
    ]
    for r in rows:
        lines.append(
            f"{sysid}\t1\t{r.name}\t{format_value(r.type, r.value)}\t{_qgc_type(r)}"
        )
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- MAVProxy / Mission Planner


def parse_mavproxy(text: str, path: str = "profile.parm") -> Profile:
    label = os.path.basename(path)
    entries: list[ProfileEntry] = []
    names: dict[str, int] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        content = line.split("#", 1)[0].strip()
        if not content:
            continue
        fields = [f.strip() for f in content.split(",")] if "," in content else content.split()
        if len(fields) != 2:
            raise UsageError(
                f"{label} line {number}: expected 'NAME VALUE' or 'NAME,VALUE', got "
                f"{content!r}"
            )
        name, value = fields
        if name in names:
            raise UsageError(
                f"{label} line {number}: {name} is also set on line {names[name]}; give it once"
            )
        names[name] = number
        entries.append(ProfileEntry(name, value, number))
    return Profile(path, "mavproxy", tuple(entries))


def dump_mavproxy(rows: Sequence[ExportRow], *, header: str) -> str:
    lines = [f"# {header}"]
    width = max((len(r.name) for r in rows), default=0)
    for r in rows:
        lines.append(f"{r.name.ljust(width)} {format_value(r.type, r.value)}")
    return "\n".join(lines) + "\n"


def dump_missionplanner(rows: Sequence[ExportRow], *, header: str) -> str:
    """Mission Planner's `.param`: NAME,VALUE per line (what its "Save to file" writes)."""
    lines = [f"# {header}"]
    lines.extend(f"{r.name},{format_value(r.type, r.value)}" for r in rows)
    return "\n".join(lines) + "\n"


def dump(fmt: Format, rows: Sequence[ExportRow], *, header: str, vehicle: str | None) -> str:
    if fmt == "yaml":
        return dump_yaml(rows, header=header, vehicle=vehicle)
    if fmt == "qgc":
        return dump_qgc(rows, header=header)
    if fmt == "missionplanner":
        return dump_missionplanner(rows, header=header)
    return dump_mavproxy(rows, header=header)
