"""Rally points and missions in files: rtlctl YAML and QGroundControl `.plan` (JSON).

Reading turns a file into `PointSpec`s that still say how each point was written (absolute
lat/lon, or metres from a home not yet known), so the checks in `validate` can name the exact
point and line; `load_rally_points` / `load_mission` are the one-call loaders for offline use
(`plan --rally FILE --mission FILE`). Writing produces files that round-trip through
`rtlctl rally set` and that QGroundControl opens.

rtlctl YAML:

    format: rtlctl-rally/1          # optional
    points:
      - {lat_deg: 47.3987, lon_deg: 8.5456, alt_m: 30, frame: home}   # alt above home
      - {lat_deg: 47.3967, lon_deg: 8.5466, alt_m: 520, frame: amsl}  # alt above sea level
      - {north_m: 120, east_m: -40, up_m: 25}                         # from home, alt above it

QGC `.plan`: `rallyPoints.points` = `[[lat, lon, alt_above_home], ...]` (QGC's rally points are
always relative to home); everything else in the plan is ignored on reading and kept on
rewriting. Every problem is a `UsageError` (exit 2) naming the file, the point and the fix.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from rtlctl.base.errors import UsageError
from rtlctl.base.inputs import as_number, compose_yaml, load_yaml, loads_json, read_text_file
from rtlctl.base.outpaths import write_atomically
from rtlctl.base.waypoints import Frame, MavCmd, Mission, MissionItem, RallyPoint
from rtlctl.core.returnlogic import haversine_m, ned_from

FORMAT_TAG = "rtlctl-rally/1"
FileKind = Literal["yaml", "plan"]

# Frame words and numbers a file may use → the frame rtlctl writes (never 5 or 6: §9).
_FRAME_WORDS: dict[str, Frame] = {
    "amsl": Frame.GLOBAL, "global": Frame.GLOBAL,
    "home": Frame.GLOBAL_RELATIVE_ALT, "relative": Frame.GLOBAL_RELATIVE_ALT,
}
_FRAME_NUMBERS: dict[int, Frame] = {
    int(Frame.GLOBAL): Frame.GLOBAL, int(Frame.GLOBAL_INT): Frame.GLOBAL,
    int(Frame.GLOBAL_RELATIVE_ALT): Frame.GLOBAL_RELATIVE_ALT,
    int(Frame.GLOBAL_RELATIVE_ALT_INT): Frame.GLOBAL_RELATIVE_ALT,
}
Home = tuple[float, float, float]  # (lat_deg, lon_deg, alt_amsl_m)


@dataclass(frozen=True)
class PointSpec:
    """One rally point as the file gives it, before home is known.

    Either absolute (`lat_deg`, `lon_deg`, `alt_m` in `frame`) or local (`north_m`, `east_m`
    from home, `alt_m` above home, frame 3 once resolved).
    """

    origin: str  # "rally.yaml point 2 (line 7)": where to look when it is wrong
    alt_m: float
    frame: Frame
    lat_deg: float | None = None
    lon_deg: float | None = None
    north_m: float | None = None
    east_m: float | None = None
    note: str | None = None  # e.g. "frame 6 in the file: written as frame 3"

    @property
    def needs_home(self) -> bool:
        return self.north_m is not None


@dataclass(frozen=True)
class RallyFile:
    path: str
    kind: FileKind
    specs: tuple[PointSpec, ...]
    planned_home: Home | None = None  # a .plan's mission.plannedHomePosition (informative)


# ---------------------------------------------------------------- reading


def _read_text(path: str, what: str) -> str:
    return read_text_file(path, what, "give a .yaml or .plan file")


def detect_kind(path: str, text: str) -> FileKind:
    suffix = Path(path).suffix.lower()
    if suffix == ".plan" or suffix == ".json":
        return "plan"
    if suffix in (".yaml", ".yml"):
        return "yaml"
    return "plan" if text.lstrip().startswith("{") else "yaml"


def read_rally_file(path: str) -> RallyFile:
    """Parse a rally file (shape and types only; `validate` checks the values)."""
    text = _read_text(path, "rally file")
    kind = detect_kind(path, text)
    specs, home = (_parse_plan_rally(text, path) if kind == "plan"
                   else (_parse_yaml_rally(text, path), None))
    if not specs:
        where = "rallyPoints.points" if kind == "plan" else "points:"
        raise UsageError(f"{_label(path)}: no rally points in {where}; add at least one (to "
                         "remove the vehicle's rally points use `rtlctl rally clear`)")
    return RallyFile(path, kind, tuple(specs), home)


def _label(path: str) -> str:
    return os.path.basename(path) or path


def _yaml_root(text: str, path: str) -> tuple[Any, Any]:
    label = _label(path)
    try:
        node = compose_yaml(text)
        data = load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "malformed YAML"
        raise UsageError(f"{label}{where}: {problem}; fix the YAML syntax") from None
    return node, data


def _item_lines(node: Any, key: str) -> list[int]:
    """1-based start line of each item of the sequence under `key` (for messages)."""
    if not isinstance(node, yaml.MappingNode):
        return []
    for k, v in node.value:
        if isinstance(k, yaml.ScalarNode) and k.value == key and isinstance(v, yaml.SequenceNode):
            return [item.start_mark.line + 1 for item in v.value]
    return []


def _number(value: Any, origin: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UsageError(f"{origin}: {key} {value!r} is not a number; give it in plain "
                         "numbers (degrees, metres), e.g. 47.3977")
    x = as_number(value)  # a 400-digit int is inf here, not an OverflowError
    assert x is not None
    return x


def _frame(value: Any, origin: str) -> tuple[Frame, str | None]:
    if isinstance(value, str) and value.strip().lower() in _FRAME_WORDS:
        return _FRAME_WORDS[value.strip().lower()], None
    if isinstance(value, int) and not isinstance(value, bool) and value in _FRAME_NUMBERS:
        frame = _FRAME_NUMBERS[value]
        if value != int(frame):
            return frame, (f"frame {value} in the file is written as frame {int(frame)} "
                           "(PX4's Return reads rally points in frames 0 and 3 only)")
        return frame, None
    raise UsageError(f"{origin}: unknown frame {value!r}; use 'amsl' (altitude above sea "
                     "level, MAV_FRAME 0) or 'home' (altitude above home, MAV_FRAME 3)")


_ABS_KEYS = {"lat_deg", "lon_deg", "alt_m"}
_LOCAL_KEYS = {"north_m", "east_m", "up_m"}


def _parse_yaml_rally(text: str, path: str) -> list[PointSpec]:
    label = _label(path)
    node, data = _yaml_root(text, path)
    if data is None:
        return []
    if not isinstance(data, dict):
        raise UsageError(f"{label}: expected a mapping with a 'points:' list (see README, "
                         "`rtlctl rally`)")
    fmt = data.get("format")
    if fmt is not None and fmt != FORMAT_TAG:
        raise UsageError(f"{label}: format {fmt!r} is not {FORMAT_TAG!r}; is this a parameter "
                         "profile? rally files have a 'points:' list")
    if "points" not in data:
        raise UsageError(f"{label}: no 'points:' list; add one (see README, `rtlctl rally`)")
    raw = data["points"]
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise UsageError(f"{label}: 'points:' must be a list of points, got {type(raw).__name__}")
    lines = _item_lines(node, "points")
    specs = []
    for i, item in enumerate(raw):
        line = f" (line {lines[i]})" if i < len(lines) else ""
        specs.append(_yaml_point(item, f"{label} point {i + 1}{line}"))
    return specs


def _yaml_point(item: Any, origin: str) -> PointSpec:
    if not isinstance(item, dict):
        raise UsageError(f"{origin}: expected a mapping like {{lat_deg: 47.39, lon_deg: 8.54, "
                         "alt_m: 30, frame: home}} or {north_m: 100, east_m: 0, up_m: 30}")
    keys = set(item)
    unknown = keys - _ABS_KEYS - _LOCAL_KEYS - {"frame", "name"}
    if unknown:
        raise UsageError(f"{origin}: unknown key(s) {', '.join(sorted(map(str, unknown)))}; "
                         "use lat_deg, lon_deg, alt_m, frame — or north_m, east_m, up_m")
    if keys & _LOCAL_KEYS:
        if keys & _ABS_KEYS or "frame" in keys:
            raise UsageError(f"{origin}: mixes north_m/east_m/up_m with lat_deg/lon_deg/alt_m/"
                             "frame; give one form per point")
        missing = _LOCAL_KEYS - keys
        if missing:
            raise UsageError(f"{origin}: missing {', '.join(sorted(missing))}; a point from "
                             "home needs north_m, east_m and up_m")
        return PointSpec(origin, _number(item["up_m"], origin, "up_m"),
                         Frame.GLOBAL_RELATIVE_ALT,
                         north_m=_number(item["north_m"], origin, "north_m"),
                         east_m=_number(item["east_m"], origin, "east_m"))
    missing = _ABS_KEYS - keys
    if missing:
        raise UsageError(f"{origin}: missing {', '.join(sorted(missing))}; a point needs "
                         "lat_deg, lon_deg and alt_m (or north_m, east_m, up_m from home)")
    frame, note = _frame(item.get("frame", "home"), origin)
    return PointSpec(origin, _number(item["alt_m"], origin, "alt_m"), frame,
                     lat_deg=_number(item["lat_deg"], origin, "lat_deg"),
                     lon_deg=_number(item["lon_deg"], origin, "lon_deg"), note=note)


def _plan_root(text: str, path: str) -> dict[str, Any]:
    label = _label(path)
    try:
        data = loads_json(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{label} line {exc.lineno}: not valid JSON ({exc.msg}); a .plan file "
                         "is the JSON QGroundControl saves") from None
    if not isinstance(data, dict):
        raise UsageError(f"{label}: expected a QGroundControl plan (a JSON object)")
    if data.get("fileType", "Plan") != "Plan":
        raise UsageError(f"{label}: fileType {data.get('fileType')!r} is not 'Plan'; save the "
                         "plan from QGroundControl's Plan view")
    return data


def _planned_home(data: dict[str, Any]) -> Home | None:
    mission = data.get("mission")
    raw = mission.get("plannedHomePosition") if isinstance(mission, dict) else None
    if isinstance(raw, list) and len(raw) == 3 and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in raw):
        lat, lon, alt = (as_number(v) for v in raw)
        if lat is not None and lon is not None and alt is not None and all(
                math.isfinite(v) for v in (lat, lon, alt)):
            return lat, lon, alt
    return None


def _parse_plan_rally(text: str, path: str) -> tuple[list[PointSpec], Home | None]:
    label = _label(path)
    data = _plan_root(text, path)
    section = data.get("rallyPoints")
    if section is None:
        return [], _planned_home(data)
    if not isinstance(section, dict) or not isinstance(section.get("points", []), list):
        raise UsageError(f"{label}: rallyPoints must be {{\"version\": 2, \"points\": [[lat, "
                         "lon, alt], ...]}}")
    specs = []
    for i, raw in enumerate(section.get("points", [])):
        origin = f"{label} rallyPoints point {i + 1}"
        if not isinstance(raw, list) or len(raw) != 3:
            raise UsageError(f"{origin}: expected [lat, lon, alt_above_home], got {raw!r}")
        lat, lon, alt = (_number(v, origin, k) for v, k in zip(raw, ("lat", "lon", "alt"),
                                                                strict=True))
        specs.append(PointSpec(origin, alt, Frame.GLOBAL_RELATIVE_ALT, lat_deg=lat, lon_deg=lon))
    return specs, _planned_home(data)


# ---------------------------------------------------------------- missions


def load_mission(path: str) -> Mission:
    """A mission from a QGC `.plan` (`mission.items`) or an rtlctl YAML (`mission:` list of
    {command, frame, lat_deg, lon_deg, alt_m, params}). Raises UsageError (exit 2)."""
    text = _read_text(path, "mission file")
    if detect_kind(path, text) == "plan":
        data = _plan_root(text, path)
        mission = data.get("mission")
        raw = mission.get("items") if isinstance(mission, dict) else None
        if not isinstance(raw, list):
            raise UsageError(f"{_label(path)}: no mission.items list; save the plan from "
                             "QGroundControl with a mission in it")
        items = _plan_items(raw, _label(path))
    else:
        _node, data = _yaml_root(text, path)
        raw = data.get("mission") if isinstance(data, dict) else None
        if not isinstance(raw, list):
            raise UsageError(f"{_label(path)}: no 'mission:' list of items")
        items = [_yaml_item(it, f"{_label(path)} mission item {i + 1}")
                 for i, it in enumerate(raw)]
    return Mission(tuple(MissionItem(seq, i.command, i.frame, i.lat_deg, i.lon_deg, i.alt_m,
                                     i.params, i.autocontinue) for seq, i in enumerate(items)))


def _plan_items(raw: list[Any], label: str) -> list[MissionItem]:
    items: list[MissionItem] = []
    for i, it in enumerate(raw):
        origin = f"{label} mission item {i + 1}"
        if not isinstance(it, dict):
            raise UsageError(f"{origin}: expected a JSON object")
        if it.get("type") == "ComplexItem":
            inner = (it.get("TransectStyleComplexItem") or {}).get("Items")
            if not isinstance(inner, list):
                raise UsageError(f"{origin}: complex item {it.get('complexItemType')!r} has no "
                                 "Items list rtlctl can read; re-save it in a recent QGC")
            items.extend(_plan_items(inner, f"{origin} (complex)"))
            continue
        cmd, frame, params = it.get("command"), it.get("frame"), it.get("params")
        if not isinstance(cmd, int) or not isinstance(frame, int) or not isinstance(
                params, list) or len(params) != 7:
            raise UsageError(f"{origin}: expected a SimpleItem with command, frame and 7 params")
        vals = [math.nan if v is None else _number(v, origin, f"param{k + 1}")
                for k, v in enumerate(params)]
        items.append(MissionItem(len(items), cmd, frame, vals[4], vals[5], vals[6],
                                 (vals[0], vals[1], vals[2], vals[3]),
                                 bool(it.get("autoContinue", True))))
    return items


def _yaml_item(it: Any, origin: str) -> MissionItem:
    if not isinstance(it, dict) or "command" not in it:
        raise UsageError(f"{origin}: expected a mapping with command (e.g. NAV_LAND or 21), "
                         "frame, lat_deg, lon_deg, alt_m")
    cmd_raw = it["command"]
    if isinstance(cmd_raw, str) and cmd_raw.upper().removeprefix("MAV_CMD_") in MavCmd.__members__:
        cmd = int(MavCmd[cmd_raw.upper().removeprefix("MAV_CMD_")])
    elif isinstance(cmd_raw, int) and not isinstance(cmd_raw, bool):
        cmd = cmd_raw
    else:
        raise UsageError(f"{origin}: unknown command {cmd_raw!r}; use a MAV_CMD number or one of "
                         f"{', '.join(MavCmd.__members__)}")
    frame_raw = it.get("frame", "home")
    frame = int(_frame(frame_raw, origin)[0]) if isinstance(frame_raw, str) else int(frame_raw)
    params = it.get("params", [0, 0, 0, 0])
    if not isinstance(params, list) or len(params) != 4:
        raise UsageError(f"{origin}: params must be a list of 4 numbers")
    p = [_number(v, origin, "params") for v in params]
    return MissionItem(0, cmd, frame, _number(it.get("lat_deg", 0.0), origin, "lat_deg"),
                       _number(it.get("lon_deg", 0.0), origin, "lon_deg"),
                       _number(it.get("alt_m", 0.0), origin, "alt_m"), (p[0], p[1], p[2], p[3]))


# ---------------------------------------------------------------- writing


def _fmt(x: float, digits: int) -> str:
    return f"{x:.{digits}f}".rstrip("0").rstrip(".") if math.isfinite(x) else "null"


def rally_yaml(points: Sequence[RallyPoint], home: Home | None, source: str = "") -> str:
    """An rtlctl rally file for `points` as stored (frames 5/6 written as amsl/home, with a
    comment: `rally set` of this file writes frames 0/3)."""
    lines = [f"# rally points{' read from ' + source if source else ''} by rtlctl",
             f"format: {FORMAT_TAG}", "points:"]
    if not points:
        lines[-1] = "points: []"
    for i, p in enumerate(points, start=1):
        word = "home" if p.frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT) \
            else "amsl"
        notes = []
        if home is not None:
            notes.append(f"{haversine_m(home[0], home[1], p.lat_deg, p.lon_deg):.0f} m from home")
        if not p.return_safe:
            notes.append(f"stored in frame {p.frame}, which PX4's Return cannot use; rally set "
                         f"writes frame {3 if word == 'home' else 0}")
        comment = f"  # {i}: {'; '.join(notes)}" if notes else f"  # {i}"
        lines.append(f"  - {{lat_deg: {_fmt(p.lat_deg, 7)}, lon_deg: {_fmt(p.lon_deg, 7)}, "
                     f"alt_m: {_fmt(p.alt_m, 2)}, frame: {word}}}{comment}")
    return "\n".join(lines) + "\n"


def _alt_above_home(p: RallyPoint, home: Home | None) -> float:
    if p.frame in (Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT):
        return p.alt_m
    if home is None:
        raise UsageError("a .plan stores rally altitudes above home, and the vehicle has no "
                         "home position to convert its AMSL points; wait for a GPS fix, or "
                         "write YAML (-o FILE.yaml)")
    return p.alt_m - home[2]


def plan_json(points: Sequence[RallyPoint], home: Home | None,
              existing: dict[str, Any] | None = None) -> str:
    """A QGC plan with these rally points; `existing` (a parsed .plan) keeps its mission and
    geofence, so rewriting a crew's plan changes only its rallyPoints."""
    rally = {"version": 2, "points": [
        [round(p.lat_deg, 7), round(p.lon_deg, 7), round(_alt_above_home(p, home), 2)]
        for p in points]}
    if existing is not None:
        doc = dict(existing)
        doc["rallyPoints"] = rally
    else:
        planned = [round(home[0], 7), round(home[1], 7), round(home[2], 2)] if home else [
            round(points[0].lat_deg, 7), round(points[0].lon_deg, 7), 0] if points else [0, 0, 0]
        doc = {
            "fileType": "Plan", "version": 1, "groundStation": "rtlctl",
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15,
                        "hoverSpeed": 5, "items": [], "plannedHomePosition": planned},
            "geoFence": {"version": 2, "circles": [], "polygons": []},
            "rallyPoints": rally,
        }
    return json.dumps(doc, indent=4) + "\n"


def existing_plan(path: str) -> dict[str, Any] | None:
    """The plan already at `path` if it is one (its mission and fence are kept), else None."""
    try:
        return _plan_root(_read_text(path, "plan"), path)
    except UsageError:
        return None


def write_rally_file(path: str, points: Sequence[RallyPoint], home: Home | None, kind: FileKind,
                     source: str = "") -> None:
    """Atomically: the whole file or nothing."""
    text = (plan_json(points, home, existing_plan(path) if Path(path).is_file() else None)
            if kind == "plan" else rally_yaml(points, home, source))
    write_atomically(path, text, what="-o")


def local_of(p: RallyPoint, home: Home) -> tuple[float, float]:
    """(north_m, east_m) of a point from home."""
    return ned_from(home[0], home[1], p.lat_deg, p.lon_deg)
