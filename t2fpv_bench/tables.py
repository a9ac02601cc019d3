"""Tables that commands print: one object, rendered as text, Markdown, CSV, LaTeX or JSON.

A :class:`Table` holds columns and rows of plain values (str, int, float, None); numbers are
formatted at render time (``digits`` decimals for floats, thousands separators for ints in text;
``-`` for None), so every format shows the same figures.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

#: Formats :meth:`Table.render` accepts.
FORMATS = ("text", "md", "csv", "tex", "json")


@dataclass
class Table:
    """Columns, rows and an optional title and notes.  ``align`` holds ``"l"`` or ``"r"`` per
    column (default: left for the first column, right for the others)."""

    columns: Sequence[str]
    rows: list[Sequence[Any]] = field(default_factory=list)
    title: str = ""
    notes: list[str] = field(default_factory=list)
    align: Sequence[str] | None = None
    digits: int = 3

    def add(self, *row: Any) -> None:
        """Append a row (one value per column)."""
        if len(row) != len(self.columns):
            raise ValueError(f"row has {len(row)} cells, expected {len(self.columns)}")
        self.rows.append(list(row))

    def _align(self) -> list[str]:
        if self.align is not None:
            return list(self.align)
        return ["l"] + ["r"] * (len(self.columns) - 1)

    def cell(self, value: Any, thousands: bool = True) -> str:
        """One value as text."""
        if value is None:
            return "-"
        if isinstance(value, bool):
            return "yes" if value else "no"
        if isinstance(value, float):
            return f"{value:.{self.digits}f}"
        if isinstance(value, int):
            return f"{value:,}" if thousands else str(value)
        return str(value)

    def text(self) -> str:
        """Aligned plain text with a rule under the header."""
        cells = [[self.cell(v) for v in r] for r in self.rows]
        head = [str(c) for c in self.columns]
        widths = [max(len(r[i]) for r in [head, *cells]) for i in range(len(head))]
        align = self._align()

        def line(row: Sequence[str]) -> str:
            return "  ".join(c.ljust(w) if a == "l" else c.rjust(w)
                             for c, w, a in zip(row, widths, align, strict=True)).rstrip()

        out = [self.title] if self.title else []
        out += [line(head), "  ".join("-" * w for w in widths)]
        out += [line(r) for r in cells]
        out += self.notes
        return "\n".join(out)

    def markdown(self) -> str:
        """A GitHub-flavoured Markdown table (``|`` in cells escaped)."""
        def esc(s: str) -> str:
            return s.replace("|", "\\|")

        align = ["---:" if a == "r" else ":---" for a in self._align()]
        out = [f"**{esc(self.title)}**", ""] if self.title else []
        out.append("| " + " | ".join(esc(str(c)) for c in self.columns) + " |")
        out.append("| " + " | ".join(align) + " |")
        out += ["| " + " | ".join(esc(self.cell(v)) for v in r) + " |" for r in self.rows]
        if self.notes:
            out += [""] + [esc(n) for n in self.notes]
        return "\n".join(out)

    def csv(self) -> str:
        """CSV with a header row; numbers unformatted (full precision), None empty."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.columns)
        for r in self.rows:
            writer.writerow(["" if v is None else v for v in r])
        return buf.getvalue().rstrip("\n")

    def latex(self) -> str:
        """A ``tabular`` (booktabs rules) with LaTeX special characters escaped."""
        spec = "".join(self._align())
        out = [f"% {latex_escape(self.title)}"] if self.title else []
        out += [f"\\begin{{tabular}}{{{spec}}}", "\\toprule",
                " & ".join(latex_escape(str(c)) for c in self.columns) + " \\\\", "\\midrule"]
        out += [" & ".join(latex_escape(self.cell(v, thousands=False)) for v in r) + " \\\\"
                for r in self.rows]
        out += ["\\bottomrule", "\\end{tabular}"]
        return "\n".join(out)

    def to_dict(self) -> dict[str, Any]:
        """Columns, rows (raw values), title and notes."""
        return {"title": self.title, "columns": list(self.columns),
                "rows": [list(r) for r in self.rows], "notes": list(self.notes)}

    def render(self, fmt: str = "text") -> str:
        """The table in one of :data:`FORMATS`."""
        if fmt == "text":
            return self.text()
        if fmt == "md":
            return self.markdown()
        if fmt == "csv":
            return self.csv()
        if fmt == "tex":
            return self.latex()
        if fmt == "json":
            return json.dumps(self.to_dict(), allow_nan=False)
        raise ValueError(f"unknown table format {fmt!r}: expected one of {', '.join(FORMATS)}")


_LATEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
          "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
          "^": r"\textasciicircum{}"}


def format_duration(seconds: float) -> str:
    """A short duration for people: ``40s``, ``12m30s``, ``1h05m``."""
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


def plural(n: int, word: str, words: str | None = None) -> str:
    """``1 agent``, ``2 agents`` (``words``: an irregular plural)."""
    return f"{n:,} {word}" if n == 1 else f"{n:,} {words or word + 's'}"


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    return "".join(_LATEX.get(ch, ch) for ch in text)
