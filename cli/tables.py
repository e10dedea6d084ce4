"""Tables for the terminal that never cut a number.

Rich shrinks a table that is wider than the terminal by eliding cells (``94.…``,
``p = 0.0…``). :class:`Table` keeps every cell whole instead:

* a column whose cells are all numbers (digits, signs, points, ``e``, ``%``, brackets,
  dashes) is as wide as its widest cell, never wrapped or cut; its header wraps at spaces;
* the other columns (names, paths, labels) fold onto more lines, down to
  :data:`TEXT_MIN_WIDTH` characters;
* a table that still does not fit is wrapped like a page: its first column (what a row
  is) is repeated in front of each part, and each part takes as many of the other columns
  as fit, in order; the title goes over the first part, the caption under the last.
"""

from __future__ import annotations

import re
from typing import Any

from rich.table import Column
from rich.table import Table as RichTable
from rich.text import Text

#: Text columns keep at least this many characters a line (they fold below it).
TEXT_MIN_WIDTH = 6
#: Characters a part of a wrapped table keeps free.
SLACK = 4
#: A cell made of numbers alone: "94.78", "-1.2e-05", "4.67 [4.67 – 4.67]", "0.018 %", "".
_NUMERIC = re.compile(r"^[\s\d.,:;+\-–eE%()\[\]x×/<>=~pP*]*$")


def _plain(cell: Any) -> str:
    return cell.plain if isinstance(cell, Text) else str(cell)


def _widest(lines: list[str]) -> int:
    return max((len(line) for c in lines for line in (c.splitlines() or [""])), default=0)


class Table(RichTable):
    """A rich table whose number columns are never cut (module docstring)."""

    def _fit_columns(self) -> list[int]:
        """Set each column's minimum width and overflow; return the widths a line needs."""
        needs = []
        for column in self.columns:
            cells = [_plain(c) for c in column._cells]
            header_word = max((len(w) for w in _plain(column.header).split()), default=0)
            column.overflow = "fold"
            if cells and all(_NUMERIC.match(c) for c in cells):
                column.min_width = max(column.min_width or 0, _widest(cells), header_word)
            else:
                column.min_width = max(
                    column.min_width or 0,
                    min(_widest(cells), TEXT_MIN_WIDTH),
                    min(header_word, TEXT_MIN_WIDTH),
                )
            needs.append(column.min_width + 3)  # padding both sides and a border
        return needs

    def __rich_console__(self, console: Any, options: Any) -> Any:
        needs = self._fit_columns()
        if sum(needs) + 1 + SLACK <= options.max_width or len(self.columns) <= 2:
            yield from super().__rich_console__(console, options)
            return
        parts: list[list[int]] = []
        # Rich's own fitting lands a character or two above the minima: keep that slack.
        room = options.max_width - 1 - needs[0] - SLACK
        current: list[int] = []
        used = 0
        for k in range(1, len(self.columns)):
            if current and used + needs[k] > room:
                parts.append(current)
                current, used = [], 0
            current.append(k)
            used += needs[k]
        parts.append(current)
        for n, part in enumerate(parts):
            yield self._part([0, *part], first=n == 0, last=n == len(parts) - 1)

    def _part(self, indices: list[int], first: bool, last: bool) -> RichTable:
        """The columns ``indices`` of this table, as a table of their own."""
        part = RichTable(
            title=self.title if first else None,
            caption=self.caption if last else None,
            title_justify=self.title_justify,
            caption_justify=self.caption_justify,
            box=self.box,
            show_header=self.show_header,
            show_lines=self.show_lines,
            header_style=self.header_style,
            title_style=self.title_style,
            caption_style=self.caption_style,
            show_edge=self.show_edge,
            pad_edge=self.pad_edge,
            padding=self.padding,
            collapse_padding=self.collapse_padding,
            expand=self.expand,
            leading=self.leading,
            row_styles=self.row_styles,
            border_style=self.border_style,
            safe_box=self.safe_box,
        )
        columns = [self.columns[k] for k in indices]
        for column in columns:
            part.add_column(
                column.header,
                justify=column.justify,
                style=column.style,
                header_style=column.header_style,
                min_width=column.min_width,
                overflow=column.overflow,
                no_wrap=column.no_wrap,
            )
        for row in range(self.row_count):
            meta = self.rows[row]  # its style and section end, as in the whole table
            part.add_row(
                *(column._cells[row] for column in columns),
                style=meta.style,
                end_section=meta.end_section,
            )
        return part


__all__ = ["Column", "Table"]
