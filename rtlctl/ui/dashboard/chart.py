"""The altitude-against-distance profile as text rows: the plan dotted, the flight over it.

The planned path is drawn once per plan and scale (it never changes while watching); while
watching, `ProfileChart` lays only the points flown since the last frame over it.
"""

from __future__ import annotations

import functools
import itertools

from rtlctl.core.planning import profile_points
from rtlctl.core.returnlogic import Plan
from rtlctl.ui.dashboard.context import WIDTH

CHART_ROWS = 7
GROUND = "▒"

# (distance from the destination, ground above it): core.terrain's profile; () without --terrain
Ground = tuple[tuple[float, float], ...]


def profile_chart(
    plan: Plan,
    flown: tuple[tuple[float, float], ...],
    width: int = WIDTH - 12,
    rows: int = CHART_ROWS,
    ground: Ground = (),
) -> list[str]:
    """Altitude (up) against distance from the destination (at the left: home, or "dest" for a
    rally point or the mission landing, altitudes then above it) as text rows.

    '·' the planned path, '•' the path flown so far, '◆' where the vehicle is now, '▒' the
    ground (with --terrain).
    """
    x_max = max(plan.distance_m, max((d for d, _ in flown), default=0.0), 1.0) * 1.05
    y_max = max(_plan_top(plan, ground), max((a for _, a in flown), default=0.0)) * 1.1
    grid = [list(row) for row in _planned_grid(plan, width, rows, x_max, y_max, ground)]
    sx = (width - 1) / x_max
    sy = (rows - 1) / y_max
    for d, a in flown:
        grid[_row(a, sy, rows)][_col(d, sx, width)] = "•"
    if flown:
        d, a = flown[-1]
        grid[_row(a, sy, rows)][_col(d, sx, width)] = "◆"
    origin = "home" if plan.returns_home else "dest"
    return _frame(grid, x_max, y_max, width, origin)


class ProfileChart:
    """`profile_chart` kept up to date point by point: the flown track only ever grows (or is
    thinned, which redraws it), so each frame draws the points that are new since the last one
    instead of the whole track — the same rows, for a fraction of the work."""

    def __init__(self, plan: Plan, width: int = WIDTH - 12, rows: int = CHART_ROWS,
                 ground: Ground = ()) -> None:
        self.plan, self.width, self.rows, self.ground = plan, width, rows, ground
        self._plan_x = max(plan.distance_m, 1.0)
        self._plan_y = _plan_top(plan, ground)
        self._grid: list[list[str]] = []
        self._scale: tuple[float, float] | None = None
        self._drawn: tuple[tuple[float, float], ...] = ()
        self._d_max = self._a_max = 0.0
        self._now: tuple[int, int] | None = None  # the cell of '◆'
        self._lines: list[str] = []
        self._origin = "home" if plan.returns_home else "dest"

    def lines(self, flown: tuple[tuple[float, float], ...]) -> list[str]:
        if (flown is self._drawn or flown == self._drawn) and self._lines:
            return self._lines
        n = len(self._drawn)
        # The monitor's track only appends, or thins itself (every other point dropped): two
        # probes tell which without comparing the whole track.
        grows = n <= len(flown) and (
            n == 0 or (flown[n - 1] == self._drawn[-1] and flown[n // 2] == self._drawn[n // 2])
        )
        new = flown[n:] if grows else flown
        if not grows:
            self._d_max = self._a_max = 0.0
        for d, a in new:
            self._d_max = max(self._d_max, d)
            self._a_max = max(self._a_max, a)
        x_max = max(self._plan_x, self._d_max) * 1.05
        y_max = max(self._plan_y, self._a_max) * 1.1
        if not grows or (x_max, y_max) != self._scale:
            self._scale = (x_max, y_max)
            self._grid = [
                list(row) for row in _planned_grid(self.plan, self.width, self.rows, x_max, y_max,
                                                   self.ground)
            ]
            self._now = None
            new = flown
        sx = (self.width - 1) / x_max
        sy = (self.rows - 1) / y_max
        grid, rows, width = self._grid, self.rows, self.width
        if self._now is not None:
            grid[self._now[0]][self._now[1]] = "•"
        for d, a in new:
            grid[_row(a, sy, rows)][_col(d, sx, width)] = "•"
        if flown:
            d, a = flown[-1]
            self._now = (_row(a, sy, rows), _col(d, sx, width))
            grid[self._now[0]][self._now[1]] = "◆"
        self._drawn = flown
        self._lines = _frame(grid, x_max, y_max, width, self._origin)
        return self._lines


def _col(d: float, sx: float, width: int) -> int:
    return min(width - 1, max(0, round(d * sx)))


def _row(a: float, sy: float, rows: int) -> int:
    return min(rows - 1, max(0, round((rows - 1) - a * sy)))


@functools.lru_cache(maxsize=8)
def _plan_top(plan: Plan, ground: Ground = ()) -> float:
    return max([plan.return_alt_m, *(a for _, a in profile_points(plan)),
                *(g for _, g in ground), 1.0])


@functools.lru_cache(maxsize=8)
def _planned_grid(
    plan: Plan, width: int, rows: int, x_max: float, y_max: float, ground: Ground = ()
) -> tuple[str, ...]:
    """The planned path drawn once per plan and scale: it never changes while watching."""
    grid = [[" "] * width for _ in range(rows)]
    sx, sy = (width - 1) / x_max, (rows - 1) / y_max
    for d, g in ground:  # the highest ground per column, filled down to the chart's floor
        col = _col(d, sx, width)
        for r in range(_row(g, sy, rows), rows):
            grid[r][col] = GROUND
    steps = max(2, 2 * width)
    for (d0, a0), (d1, a1) in itertools.pairwise(profile_points(plan)):
        for i in range(steps + 1):
            f = i / steps
            grid[_row(a0 + (a1 - a0) * f, sy, rows)][_col(d0 + (d1 - d0) * f, sx, width)] = "·"
    return tuple("".join(row) for row in grid)


def _frame(
    grid: list[list[str]], x_max: float, y_max: float, width: int, origin: str = "home"
) -> list[str]:
    rows = len(grid)
    label_w = 6
    lines = []
    for i, row in enumerate(grid):
        label = f"{y_max:.0f} m" if i == 0 else "0" if i == rows - 1 else ""
        lines.append(f"{label:>{label_w}}│{''.join(row)}")
    axis = f"{'':>{label_w}}└{origin}" + "─" * max(0, width - 4 - len(f" {x_max:.0f} m"))
    lines.append(f"{axis} {x_max:.0f} m"[: label_w + 1 + width + 4])
    return lines
