"""Fixed-size text frames redrawn in place on a terminal, for a few microseconds each.

rich's Live lays a renderable out from scratch on every refresh (measure, wrap, crop, pad —
about 8 ms for the 80×22 dashboard, most of the watch loop's CPU). A dashboard whose layout
never changes needs none of that: its views produce lines of styled spans already cut to width,
and `InPlace` writes them over the previous frame with one cursor move and one write. rich is
still the source of the colour codes (per style, once) and of the console (its file, colour
system and size), so NO_COLOR, a dumb terminal or a recording console behave as with rich.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import IO

from rich.cells import cell_len
from rich.console import COLOR_SYSTEMS, Console
from rich.style import Style
from rich.text import Text

Span = tuple[str, str]  # (text, rich style string; "" for plain)
Line = tuple[Span, ...]

ERASE_TO_END = "\x1b[K"
HIDE_CURSOR = "\x1b[?25l"
SHOW_CURSOR = "\x1b[?25h"
_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def width_of(text: str) -> int:
    return len(text) if text.isascii() else cell_len(text)


def fit(text: str, width: int) -> str:
    """Exactly `width` columns: a long text is cut with an ellipsis, a short one padded (a wrap
    would change the frame's height and make it jump)."""
    w = width_of(text)
    if w <= width:
        return text + " " * (width - w)
    while text and width_of(text) > width - 1:
        text = text[:-1]
    return text + "…" + " " * (width - 1 - width_of(text))


def line_width(line: Line) -> int:
    return sum(width_of(text) for text, _ in line)


def fit_line(line: Line, width: int) -> Line:
    """A line cut (with an ellipsis) or padded to exactly `width` columns."""
    out: list[Span] = []
    left = width
    for i, (text, style) in enumerate(line):
        w = width_of(text)
        if w < left or (w == left and i == len(line) - 1):
            out.append((text, style))
            left -= w
            continue
        out.append((fit(text, left), style))
        return tuple(out)
    if left:
        out.append((" " * left, ""))
    return tuple(out)


def boxed(
    lines: Sequence[Line],
    *,
    width: int,
    title: str,
    subtitle: Span,
    border_style: str,
    fitted: bool = False,
) -> list[Line]:
    """A panel like rich's Panel(padding=(0, 1)): title top left, subtitle bottom right.

    `fitted`: every line is already exactly `width - 4` columns (no measuring needed)."""
    inner = width - 4
    title_text = f" {title} "
    top_fill = max(0, width - 3 - width_of(title_text))
    top: Line = (("╭─", border_style), (title_text, "bold"), ("─" * top_fill + "╮", border_style))
    sub_text = f" {subtitle[0]} "
    bottom_fill = max(0, width - 3 - width_of(sub_text))
    bottom: Line = (
        ("╰" + "─" * bottom_fill, border_style),
        (sub_text, subtitle[1]),
        ("─╯", border_style),
    )
    left: Span = ("│ ", border_style)
    right: Span = (" │", border_style)
    if fitted:
        return [top, *((left, *line, right) for line in lines), bottom]
    return [top, *((left, *fit_line(line, inner), right) for line in lines), bottom]


class BoxedFrames:
    """`boxed` for a view drawn again and again: a line that did not change since the last
    frame comes back as the very same object, so `InPlace` reuses its escape codes and the
    view can tell an unchanged frame without comparing text."""

    def __init__(self, *, width: int, title: str, subtitle: Span) -> None:
        self.width, self.title, self.subtitle = width, title, subtitle
        self.changed = True  # whether the last `lines` differed from the frame before
        self._style: str | None = None
        self._top: Line = ()
        self._bottom: Line = ()
        self._content: list[Line] = []
        self._boxed: list[Line] = []

    def lines(self, content: Sequence[Line], border_style: str) -> list[Line]:
        """`content`, each line exactly `width - 4` columns, framed."""
        if border_style != self._style:
            self._style = border_style
            frame = boxed(
                [], width=self.width, title=self.title, subtitle=self.subtitle,
                border_style=border_style,
            )
            self._top, self._bottom = frame[0], frame[-1]
            self._content, self._boxed = [], []
            self.changed = True
        else:
            self.changed = len(content) != len(self._content)
        left: Span = ("│ ", border_style)
        right: Span = (" │", border_style)
        last, was = self._content, self._boxed
        out: list[Line] = [self._top]
        for i, line in enumerate(content):
            if i < len(last) and (line is last[i] or line == last[i]):
                out.append(was[i])
            else:
                out.append((left, *line, right))
                self.changed = True
        out.append(self._bottom)
        self._content = list(content)
        self._boxed = out[1:-1]
        return out


def plain(line: Line) -> str:
    return "".join(text for text, _ in line)


def to_text(lines: Sequence[Line]) -> Text:
    """The same lines as one rich Text (for tests, and for printing a frame once)."""
    out = Text(no_wrap=True, overflow="crop")
    for n, line in enumerate(lines):
        if n:
            out.append("\n")
        for text, style in line:
            out.append(text, style=style or None)
    return out


def strip_ansi(text: str) -> str:
    return _ANSI.sub("", text)


class StyleCodes:
    """Each style's opening escape sequence for one console, computed once."""

    def __init__(self, console: Console) -> None:
        name = console.color_system
        self._color_system = COLOR_SYSTEMS.get(name) if name is not None else None
        self._open: dict[str, str] = {}

    def open(self, style: str) -> str:
        code = self._open.get(style)
        if code is None:
            code = ""
            if self._color_system is not None and style:
                rendered = Style.parse(style).render("\0", color_system=self._color_system)
                code = rendered.split("\0", 1)[0]
            self._open[style] = code
        return code

    def render(self, line: Line) -> str:
        parts: list[str] = []
        for text, style in line:
            code = self.open(style) if style else ""
            parts.append(f"{code}{text}\x1b[0m" if code else text)
        return "".join(parts)


class InPlace:
    """Writes frames over one another, like rich's Live but with no layout work.

    Each frame is one write: back to the first line of the previous frame, then every line
    followed by erase-to-end-of-line. Frames taller than the terminal are cut, so the cursor
    never has to climb above the top of the screen.
    """

    def __init__(self, console: Console, file: IO[str] | None = None) -> None:
        self.console = console
        self._file: IO[str] = file if file is not None else console.file
        self._codes = StyleCodes(console)
        self._height = 0
        self._cursor_hidden = False
        self._last: list[Line] = []
        self._rendered: list[str] = []

    def draw(self, lines: Sequence[Line]) -> None:
        rows = max(1, self.console.size.height)
        shown = lines[:rows]
        out: list[str] = []
        if not self._cursor_hidden and self.console.is_terminal:
            out.append(HIDE_CURSOR)
            self._cursor_hidden = True
        if self._height:
            out.append("\r")
            if self._height > 1:
                out.append(f"\x1b[{self._height - 1}A")
        render, last, was = self._codes.render, self._last, self._rendered
        rendered = [
            was[i] if i < len(last) and line is last[i] else render(line) + ERASE_TO_END
            for i, line in enumerate(shown)
        ]
        self._last, self._rendered = list(shown), rendered
        out.append("\n".join(rendered))
        self._file.write("".join(out))
        self._file.flush()
        self._height = len(shown)

    def close(self) -> None:
        """Leave the last frame on screen and the cursor below it."""
        tail = "\n" if self._height else ""
        if self._cursor_hidden:
            tail += SHOW_CURSOR
            self._cursor_hidden = False
        if tail:
            self._file.write(tail)
            self._file.flush()
        self._height = 0
