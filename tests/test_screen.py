"""rtlctl.ui.screen (frames in place without rich's layout) and the incremental profile chart."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from rtlctl.core.monitor import Monitor, MonitorConfig
from rtlctl.core.returnlogic import Plan, ReturnParams, Rule, plan_return
from rtlctl.ui.dashboard import Context, LiveView, profile_chart
from rtlctl.ui.dashboard.chart import ProfileChart
from rtlctl.ui.screen import (
    BoxedFrames,
    InPlace,
    fit,
    fit_line,
    line_width,
    plain,
    strip_ansi,
)
from tests.replay_support import HOME, synthetic_mc_return


def _plan(distance_m: float = 100) -> Plan:
    values = {"RTL_RETURN_ALT": 30, "RTL_DESCEND_ALT": 10, "RTL_LAND_DELAY": 0, "NAV_ACC_RAD": 2}
    return plan_return(
        distance_m=distance_m, altitude_m=10, rule=Rule.PX4_1_16,
        params=ReturnParams.from_px4(values, base=ReturnParams.px4_defaults(Rule.PX4_1_16)),
    )


def test_fit_pads_and_cuts_to_the_column() -> None:
    assert fit("abc", 5) == "abc  "
    assert fit("abcdef", 4) == "abc…"
    assert fit("◆•·", 3) == "◆•·"
    assert line_width(fit_line((("Mode ", "bold"), ("RETURN and more", "")), 10)) == 10
    assert line_width(fit_line((("ab", ""),), 6)) == 6


def test_unchanged_lines_come_back_as_the_same_objects() -> None:
    frames = BoxedFrames(width=20, title="t", subtitle=("s", "dim"))
    a = frames.lines([(("x" * 16, ""),), (("y" * 16, ""),)], "blue")
    b = frames.lines([(("x" * 16, ""),), (("z" * 16, ""),)], "blue")
    assert frames.changed and a[1] is b[1] and a[2] is not b[2]
    c = frames.lines([(("x" * 16, ""),), (("z" * 16, ""),)], "blue")
    assert not frames.changed and c[2] is b[2]
    d = frames.lines([(("x" * 16, ""),), (("z" * 16, ""),)], "red")  # the border changed
    assert frames.changed and d[1] is not c[1]
    assert {line_width(line) for line in d} == {20}
    assert plain(d[0]).startswith("╭─ t ") and plain(d[-1]).endswith(" s ─╯")


def test_in_place_redraws_over_the_last_frame_in_one_write() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=80, height=24, color_system=None)
    screen = InPlace(console)
    screen.draw([(("one", ""),), (("two", ""),), (("three", ""),)])
    first = out.getvalue()
    screen.draw([(("one", ""),), (("2", ""),), (("three", ""),)])
    second = out.getvalue()[len(first):]
    assert second.startswith("\r\x1b[2A")  # back to the first line of the frame
    assert strip_ansi(second).replace("\r", "") == "one\n2\nthree"
    screen.close()
    assert out.getvalue().endswith("\n\x1b[?25h")  # cursor below the frame, visible again


def test_frames_taller_than_the_terminal_are_cut() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=80, height=5, color_system=None)
    screen = InPlace(console)
    screen.draw([((str(i), ""),) for i in range(10)])
    screen.draw([((str(i), ""),) for i in range(10)])
    assert "\x1b[4A" in out.getvalue() and "9" not in strip_ansi(out.getvalue())


def test_colours_come_from_the_console() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=80, color_system="standard")
    InPlace(console).draw([(("red", "bold red"), ("plain", ""))])
    assert "\x1b[1;31mred\x1b[0mplain" in out.getvalue()


def test_live_view_frames_are_80_wide_22_high_and_skipped_when_identical() -> None:
    plan = _plan()
    view = LiveView(Context(plan, "quad", "t"))
    monitor = Monitor(MonitorConfig(plan, HOME), 0.0)
    drawn = 0
    for s in list(synthetic_mc_return(plan, north0=100, up0=10))[:300]:
        state = monitor.update(s)
        frame = view.frame(state)
        if frame is not None:
            drawn += 1
            assert len(frame) == 22 and {line_width(line) for line in frame} == {80}
        assert view.frame(state) is None  # the same state again draws nothing
    assert drawn > 50


@st.composite
def tracks(draw: st.DrawFn) -> list[tuple[tuple[float, float], ...]]:
    """Successive profiles as the monitor hands them out: growing, sometimes thinned."""
    points: list[tuple[float, float]] = []
    out = []
    for _ in range(draw(st.integers(1, 40))):
        for _ in range(draw(st.integers(0, 5))):
            points.append((draw(st.floats(0, 160)), draw(st.floats(0, 45))))
        if points and draw(st.integers(0, 9)) == 0:
            points = points[::2]
        out.append(tuple(points))
    return out


@settings(max_examples=120, deadline=None)
@given(tracks(), st.sampled_from([40.0, 100.0, 150.0]))
def test_incremental_chart_draws_what_the_whole_chart_draws(
    profiles: list[tuple[tuple[float, float], ...]], distance_m: float
) -> None:
    plan = _plan(distance_m)
    chart = ProfileChart(plan)
    for flown in profiles:
        assert chart.lines(flown) == profile_chart(plan, flown)


def test_fleet_table_reads_at_20_rows_in_80_columns() -> None:
    from rtlctl.core.monitor import Summary
    from rtlctl.ui.dashboard.fleet import FleetRow, FleetTable

    plan = _plan()
    rows = []
    for sysid in range(1, 21):
        monitor = Monitor(MonitorConfig(plan, HOME), 0.0)
        state = None
        for s in list(synthetic_mc_return(plan, north0=100, up0=10))[: 10 * sysid]:
            state = monitor.update(s)
        summary: Summary | None = monitor.summary() if sysid == 20 else None
        rows.append(FleetRow(sysid, state, summary))
    rows[4] = FleetRow(5, note="skipped: the vehicle is on the ground")
    lines = FleetTable("rtlctl return --all · 20 vehicles").lines(rows, "footer")
    assert len(lines) <= 24 and {line_width(line) for line in lines} == {80}
    text = [plain(line) for line in lines]
    assert text[1].split() == ["│", "id", "phase", "alt/target", "m", "dist", "ETA", "bat",
                               "link", "status", "│"]
    assert any("│ 5 " in t and "skipped:" in t for t in text)
    assert any(t.startswith("│ 20 ") for t in text)
    assert "RETURN" in text[3] and "/30.0" in text[3]
