"""Hypothesis strategies for what a field crew can type: profiles, checklists, URLs, numbers.

Shared by tests/test_fuzz_inputs.py (a few thousand cases per run) and bench/fuzz.py (a long
run). Every generator mixes plausible values with the shapes that broke rtlctl before (issue
9): superscript digits, 400-digit numbers, NaN and inf spellings, deep nesting, units, device
and over-long paths. "Poisoned" variants end with an entry that is invalid whatever came
before, so a run against a vehicle must stop at validation: any write is a bug.
"""

from __future__ import annotations

from typing import Literal

from hypothesis import strategies as st

KNOWN_NAMES = (
    "RTL_RETURN_ALT", "RTL_DESCEND_ALT", "RTL_LAND_DELAY", "RTL_MIN_DIST", "RTL_CONE_ANG",
    "RTL_LOITER_RAD", "NAV_LOITER_RAD", "NAV_ACC_RAD", "COM_RC_OVERRIDE", "RTL_TYPE",
    "MPC_XY_CRUISE", "COM_OF_LOSS_T",
)
ODD_NAMES = (
    "RTL_RETURN_ALTT", "rtl_return_alt", "RTL-RETURN-ALT", "RTL_RETURN_ALT_TOO_LONG_NAME", "",
    "RTL RETURN", "ÄÖÜ_PARAM", "RTL_²", "#", "x:y", "- a", "?", "!!str", "&a", "*a", "0",
)
WEIRD_NUMBERS = (
    "²", "3²", "٣", "١٢", "1e400", "-1e400", "1e3", "1E-3", ".nan", ".NaN", "nan", "NaN", ".inf",
    "-.inf", "inf", "Infinity", "60m", "60 m", "12.5 deg", "40%", "", " ", "~", "null", "true",
    "no", "0x10", "0o17", "0b101", "1_000", "+5", "-0", "1.", ".5", "1e", "e5", "--1", "1,5",
    "1" + "0" * 400, "-1" + "0" * 400, "9" * 30, "0." + "0" * 400 + "1", "[1, 2]", "{a: 1}",
    "'40'", '"40"', "!!float 40", "!!binary aGk=", "&x 40", "*x", "1e308", "3.4e38", "3.5e38",
    "2147483648", "-2147483649", "45.0", "45.5", "200", "-5", "0", "1", "30", "90", "-1",
)
PATH_ODDITIES = (
    "/dev/zero", "/dev/null", "/etc", "~nosuchuser/p.yaml", "a" * 300 + ".yaml",
    "nonexistent/p.yaml", "", "x\x01y.yaml",
)

# No line breaks (every kind Python or YAML knows): a generated value stays on its line, so the
# poisoned last line is always parsed as written.
_SURROGATES: tuple[Literal["Cs"]] = ("Cs",)  # typed: mypy reads a bare ("Cs",) as tuple[str]
_text_chars = st.characters(
    codec="utf-8",
    exclude_categories=_SURROGATES,
    exclude_characters="\x00\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029",
)
short_text = st.text(_text_chars, max_size=12)


def numbers() -> st.SearchStrategy[str]:
    """Number-ish text: plausible values, generated floats/ints, and the known troublemakers."""
    return st.one_of(
        st.sampled_from(WEIRD_NUMBERS),
        st.integers(-(10**40), 10**40).map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.floats(-200, 500, allow_nan=False).map(lambda x: f"{x:g}"),
        short_text,
    )


def names() -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(KNOWN_NAMES), st.sampled_from(ODD_NAMES), short_text)


def _poison_value() -> st.SearchStrategy[str]:
    return st.sampled_from(("nan", "inf", "1e400", "60m", "²", "abc", "1" + "0" * 400, "٣"))


# ---------------------------------------------------------------- profiles, three formats


@st.composite
def yaml_profile(draw: st.DrawFn, poison: bool) -> str:
    lines: list[str] = []
    for key in draw(st.lists(st.sampled_from(("format", "vehicle", "description", "bogus")),
                             max_size=2, unique=True)):
        lines.append(f"{key}: {draw(st.one_of(st.sampled_from(('rtlctl-profile/1', 'mc', 'fw', 'vtol', 'x')), short_text))}")  # noqa: E501
    shape = draw(st.sampled_from(("mapping", "mapping", "mapping", "flow", "deep", "list", "none")))
    if shape == "deep":
        depth = draw(st.integers(10, 700))
        lines.append("params: " + "[" * depth + "]" * depth)
    elif shape == "list":
        lines.append("params: [" + ", ".join(draw(st.lists(numbers(), max_size=3))) + "]")
    elif shape == "none":
        lines.append(draw(short_text))
    elif shape == "flow":
        items = draw(st.lists(st.tuples(names(), numbers()), max_size=4))
        lines.append("params: {" + ", ".join(f"{n}: {v}" for n, v in items) + "}")
    else:
        lines.append("params:")
        for n, v in draw(st.lists(st.tuples(names(), numbers()), max_size=6)):
            lines.append(f"  {n}: {v}")
    if poison:
        lines.append("params:" if shape != "mapping" else "")  # a second params: is an error too
        lines.append(f"  NAV_ACC_RAD: {draw(_poison_value())}")
    return "\n".join(lines) + "\n"


@st.composite
def qgc_profile(draw: st.DrawFn, poison: bool) -> str:
    odd_ids = ("1", "1", "2", "0", "²", "٣", "-1", "x", "9" * 25)
    ids = st.one_of(st.sampled_from(odd_ids), short_text)
    types = st.one_of(st.sampled_from(("9", "6", "9", "6", "²", "3", "10", "", "٩")), short_text)
    lines = ["# Onboard parameters for Vehicle 1", "#", "# Vehicle-Id Component-Id Name Value Type"]
    for _ in range(draw(st.integers(0, 6))):
        if draw(st.integers(0, 9)) == 0:
            lines.append(draw(short_text))  # a line of anything
            continue
        fields = [draw(ids), draw(ids), draw(names()), draw(numbers()), draw(types)]
        if draw(st.integers(0, 6)) == 0:
            fields = fields[: draw(st.integers(0, 4))]
        lines.append("\t".join(fields))
    if poison:
        lines.append(f"1\t1\tNAV_ACC_RAD\t{draw(_poison_value())}\t9")
    return "\n".join(lines) + "\n"


@st.composite
def mavproxy_profile(draw: st.DrawFn, poison: bool) -> str:
    lines = ["# MAVProxy parameter file"]
    for _ in range(draw(st.integers(0, 6))):
        sep = draw(st.sampled_from((" ", ",", "\t", "  ", " , ", "=")))
        line = f"{draw(names())}{sep}{draw(numbers())}"
        if draw(st.booleans()):
            line += f"  # {draw(short_text)}"
        lines.append(line)
    if poison:
        lines.append(f"NAV_ACC_RAD {draw(_poison_value())}")
    return "\n".join(lines) + "\n"


PROFILE_SUFFIX = {"yaml": ".yaml", "qgc": ".params", "mavproxy": ".parm"}


def profile(fmt: str, poison: bool) -> st.SearchStrategy[str]:
    return {"yaml": yaml_profile, "qgc": qgc_profile, "mavproxy": mavproxy_profile}[fmt](poison)


# ---------------------------------------------------------------- checklists


def _flow(draw: st.DrawFn, fields: tuple[str, ...], values: st.SearchStrategy[str]) -> str:
    chosen = draw(st.lists(st.sampled_from(fields), max_size=len(fields), unique=True))
    return "{" + ", ".join(f"{f}: {draw(values)}" for f in chosen) + "}"


@st.composite
def checklist_step(draw: st.DrawFn, profile_paths: tuple[str, ...]) -> str:
    n = numbers()
    kind = draw(st.sampled_from((
        "gps", "home", "battery", "params", "return_altitude", "return_available", "link",
        "mode", "armed", "confirm", "wait", "wait_until", "bogus", "raw",
    )))
    if kind == "gps":
        body = _flow(draw, ("min_fix", "min_satellites", "max_hdop"),
                     st.one_of(n, st.sampled_from(("2d", "3d", "rtk", "4d"))))
    elif kind == "home":
        body = _flow(draw, ("set", "max_distance_m"), st.one_of(n, st.sampled_from(("true",))))
    elif kind == "battery":
        body = _flow(draw, ("min_percent", "min_voltage_v"), n)
    elif kind == "params":
        path = draw(st.sampled_from(profile_paths))
        body = draw(st.sampled_from((f'"{path}"', f'{{profile: "{path}", apply: true}}')))
    elif kind == "return_altitude":
        start = f"[{draw(n)}, {draw(n)}, {draw(n)}]"
        body = _flow(draw, ("min_m", "max_m", "rule"), st.one_of(
            n, st.sampled_from(("seed", "px4-1.16", "1.16", "px4-9"))))
        body = body[:-1] + (", " if len(body) > 2 else "") + f"from: {start}}}"
    elif kind == "link":
        body = _flow(draw, ("max_heartbeat_age_s", "max_loss_percent"), n)
    elif kind == "mode":
        body = draw(st.sampled_from(("HOLD", "[HOLD, POSCTL]", "[]", "FLY", "rtl")))
    elif kind == "wait":
        body = draw(st.one_of(n, st.just(f"{{seconds: {draw(n)}}}")))
    elif kind == "wait_until":
        body = (f"{{until: {{gps: {{min_satellites: {draw(n)}}}}}, timeout_s: {draw(n)}, "
                f"poll_s: {draw(n)}}}")
    elif kind == "raw":
        return f"  - {draw(short_text)}"
    else:
        body = draw(st.one_of(n, short_text))
    return f"  - {kind.replace('_until', '')}: {body}"


@st.composite
def checklist(draw: st.DrawFn, profile_paths: tuple[str, ...], poison: bool) -> str:
    lines = []
    if draw(st.booleans()):
        lines.append(f"name: {draw(short_text)}")
    if draw(st.booleans()):
        lines.append(f"stop_on_fail: {draw(st.sampled_from(('true', 'false', 'maybe', '1')))}")
    if draw(st.integers(0, 15)) == 0:
        depth = draw(st.integers(10, 700))
        lines.append("steps: " + "[" * depth + "]" * depth)
    else:
        lines.append("steps:")
        lines.extend(draw(st.lists(checklist_step(profile_paths), max_size=6)))
    if poison:
        lines.append(f"  - wait: {{seconds: {draw(_poison_value())}}}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- URLs


@st.composite
def connect_url(draw: st.DrawFn) -> str:
    scheme = draw(st.sampled_from((
        "udpin", "udpout", "tcpin", "tcpout", "serial", "serial_flowcontrol", "udp", "tcp",
        "UDPIN", "http", "",
    )))
    sep = draw(st.sampled_from(("://", "://", ":", ":/", ":///", "//", "")))
    host = draw(st.one_of(st.sampled_from((
        "127.0.0.1", "0.0.0.0", "localhost", "[::1]", "", "256.1.1.1", "١٢٧.0.0.1",
        "/dev/ttyUSB0", "dev/ttyACM0", "COM3", "127.0.0.1:1", "example.invalid",
    )), short_text))
    port = draw(st.one_of(st.sampled_from((
        "14540", "²", "0", "65536", "9" * 25, "", "-1", "٣", "57600", "5²", "fast",
    )), short_text))
    colon = draw(st.sampled_from((":", ":", "", "::")))
    return f"{scheme}{sep}{host}{colon}{port}"


# ---------------------------------------------------------------- rally files


@st.composite
def rally_yaml(draw: st.DrawFn, poison: bool) -> str:
    lines = ["points:"] if draw(st.integers(0, 9)) else [draw(short_text)]
    for _ in range(draw(st.integers(0, 5))):
        keys = draw(st.lists(st.sampled_from(("lat_deg", "lon_deg", "alt_m", "frame", "bogus")),
                             max_size=5, unique=True))
        values = st.one_of(numbers(), st.sampled_from(("amsl", "home", "3", "6", "terrain")))
        lines.append("  - {" + ", ".join(f"{k}: {draw(values)}" for k in keys) + "}")
    if poison:
        lines.append(f"  - {{lat_deg: {draw(_poison_value())}, lon_deg: 8.5, alt_m: 30}}")
    return "\n".join(lines) + "\n"


_JSON_NUMBERS = ("47.39", "8.54", "30", "1e400", "-1e400", "1" + "0" * 400, "NaN", "Infinity",
                 "91", "181", "-0", "1e-400", '"47"', "null", "true", "[]", "{}")


@st.composite
def rally_plan(draw: st.DrawFn, poison: bool) -> str:
    num = st.one_of(st.sampled_from(_JSON_NUMBERS), st.integers(-(10**30), 10**30).map(str))
    points = [f"[{draw(num)}, {draw(num)}, {draw(num)}]" for _ in range(draw(st.integers(0, 4)))]
    if poison:
        bad_lat = draw(st.sampled_from(("91", "1e400", "NaN", '"x"')))
        points.append(f"[{bad_lat}, 8.5, 30]")
    home = f"[{draw(num)}, {draw(num)}, {draw(num)}]"
    version = draw(st.sampled_from(("2", "1", '"2"', "null")))
    return ('{"fileType": "Plan", "mission": {"plannedHomePosition": ' + home + '}, '
            '"rallyPoints": {"version": ' + version + ', "points": [' + ", ".join(points) + "]}}")
