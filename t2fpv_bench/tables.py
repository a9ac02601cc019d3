"""Tables that commands print: one object, rendered as text, Markdown, CSV, LaTeX or JSON.

A :class:`Table` holds columns and rows of plain values (str, int, float, None); numbers are
formatted at render time (``digits`` decimals for floats, thousands separators for ints in text;
``-`` for None, ``--`` in LaTeX), so every format shows the same figures.

Text is made safe for each format, since names come from submitters: every format puts a cell
on one line (control, line-separator and bidi-override characters become spaces); Markdown
escapes the characters that would make markup (HTML, links, images, emphasis, code, table
pipes); CSV prefixes a text cell that a spreadsheet would run as a formula (``=``, ``+``, ``-``,
``@``) with ``'``; LaTeX escapes its special characters and writes ASCII only (accents dropped,
other characters transliterated or ``?``), so it compiles under pdflatex without inputenc.
"""

from __future__ import annotations

import csv
import io
import json
import re
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

#: Formats :meth:`Table.render` accepts.
FORMATS = ("text", "md", "csv", "tex", "json")


@dataclass
class Table:
    """Columns, rows and an optional title and notes.  ``align`` holds ``"l"`` or ``"r"`` per
    column (default: left for the first column, right for the others); the floats of the
    columns named in ``signed`` (differences) are printed with their sign (``+0.082``) in
    text, Markdown and LaTeX, CSV and JSON keeping the raw numbers."""

    columns: Sequence[str]
    rows: list[Sequence[Any]] = field(default_factory=list)
    title: str = ""
    notes: list[str] = field(default_factory=list)
    align: Sequence[str] | None = None
    digits: int = 3
    signed: Sequence[str] = ()

    def add(self, *row: Any) -> None:
        """Append a row (one value per column)."""
        if len(row) != len(self.columns):
            raise ValueError(f"row has {len(row)} cells, expected {len(self.columns)}")
        self.rows.append(list(row))

    def column_align(self) -> list[str]:
        """``"l"`` or ``"r"`` per column."""
        if self.align is not None:
            return list(self.align)
        return ["l"] + ["r"] * (len(self.columns) - 1)

    def cell(self, value: Any, thousands: bool = True, signed: bool = False) -> str:
        """One value as text (``signed``: a float with its sign)."""
        if value is None:
            return "-"
        if isinstance(value, bool):
            return "yes" if value else "no"
        if isinstance(value, float):
            return f"{value:+.{self.digits}f}" if signed else f"{value:.{self.digits}f}"
        if isinstance(value, int):
            return f"{value:,}" if thousands else str(value)
        return one_line(str(value))

    def text_cells(self, thousands: bool = True) -> list[list[str]]:
        """Every row's values as text."""
        sign = [c in self.signed for c in self.columns]
        return [[self.cell(v, thousands, s) for v, s in zip(r, sign, strict=True)]
                for r in self.rows]

    def text(self) -> str:
        """Aligned plain text with a rule under the header."""
        cells = self.text_cells()
        head = [one_line(str(c)) for c in self.columns]
        widths = [max(len(r[i]) for r in [head, *cells]) for i in range(len(head))]
        align = self.column_align()

        def line(row: Sequence[str]) -> str:
            return "  ".join(c.ljust(w) if a == "l" else c.rjust(w)
                             for c, w, a in zip(row, widths, align, strict=True)).rstrip()

        out = [one_line(self.title)] if self.title else []
        out += [line(head), "  ".join("-" * w for w in widths)]
        out += [line(r) for r in cells]
        out += [one_line(n) for n in self.notes]
        return "\n".join(out)

    def markdown(self) -> str:
        """A GitHub-flavoured Markdown table; every text is escaped (:func:`md_escape`)."""
        esc = md_escape
        align = ["---:" if a == "r" else ":---" for a in self.column_align()]
        out = [f"**{esc(self.title)}**", ""] if self.title else []
        out.append("| " + " | ".join(esc(str(c)) for c in self.columns) + " |")
        out.append("| " + " | ".join(align) + " |")
        out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in self.text_cells()]
        for n in self.notes:  # one paragraph each
            out += ["", esc(n)]
        return "\n".join(out)

    def csv(self) -> str:
        """CSV with a header row; numbers unformatted (full precision), None empty."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow([csv_text(str(c)) for c in self.columns])
        for r in self.rows:
            writer.writerow(["" if v is None else csv_text(v) if isinstance(v, str) else v
                             for v in r])
        return buf.getvalue().rstrip("\n")

    def latex(self) -> str:
        """A ``tabular`` with booktabs rules (``\\usepackage{booktabs}``, said in its first
        comment), every text escaped (:func:`latex_escape`), ``--`` for a missing value."""
        spec = "".join(self.column_align())
        out = [f"% {latex_escape(self.title)}"] if self.title else []
        out += [BOOKTABS_NOTE, f"\\begin{{tabular}}{{{spec}}}", "\\toprule",
                " & ".join(latex_escape(str(c)) for c in self.columns) + " \\\\", "\\midrule"]
        out += [" & ".join(latex_cell(c) for c in r) + " \\\\"
                for r in self.text_cells(thousands=False)]
        out += ["\\bottomrule", "\\end{tabular}"]
        out += [f"% {latex_escape(n)}" for n in self.notes]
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
          "^": r"\textasciicircum{}", "<": r"\textless{}", ">": r"\textgreater{}",
          "|": r"\textbar{}", "\u00b1": r"$\pm$", "\u00d7": r"$\times$", "\u2013": "--",
          "\u2014": "---", "\u2020": r"\dag{}", "\u00b5": r"$\mu$", "\u2212": "-",
          "\u00df": "ss", "\u00e6": "ae", "\u00c6": "AE", "\u00f8": "o", "\u00d8": "O",
          "\u0142": "l", "\u0141": "L", "\u2018": "`", "\u2019": "'", "\u201c": "``",
          "\u201d": "''"}
#: The comment every LaTeX table starts with: the package its rules need.
BOOKTABS_NOTE = "% needs \\usepackage{booktabs} (\\toprule, \\midrule, \\bottomrule)"
#: Characters that become a space in every format: C0/C1 controls, line and paragraph
#: separators, bidi embeddings, overrides and isolates.
_BREAKS = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\u202a-\u202e\u2066-\u2069]")
#: Characters Markdown (GitHub-flavoured) would read as markup, escaped with a backslash (with
#: ``[`` and ``]`` escaped, ``!`` and ``(`` can start no image or link).
_MD = frozenset("\\`*_[]<>&|~@")
#: First characters that make a spreadsheet read a cell as a formula.
_FORMULA = ("=", "+", "-", "@")
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")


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


def one_line(text: str) -> str:
    """``text`` on one line: control, line-separator and bidi characters become spaces."""
    return _BREAKS.sub(" ", text)


def md_escape(text: str) -> str:
    """``text`` as literal Markdown (one line; no HTML, link, autolink, image, emphasis, code or
    pipe)."""
    out = "".join("\\" + ch if ch in _MD else ch for ch in one_line(text))
    return out.replace("://", "\\://")  # no bare-URL autolink


def csv_text(text: str) -> str:
    """A CSV text cell on one line, prefixed with ``'`` when a spreadsheet would read it as a
    formula (starts with ``=``, ``+``, ``-`` or ``@`` and is not a plain number)."""
    text = one_line(text)
    if text.startswith(_FORMULA) and not _NUMBER.fullmatch(text):
        return "'" + text
    return text


def latex_escape(text: str) -> str:
    """``text`` as ASCII LaTeX on one line: special characters escaped, accents dropped, a few
    symbols mapped (``±``, ``×``, dashes, quotes), anything else ``?``."""
    out = []
    for ch in one_line(text):
        if ch in _LATEX:
            out.append(_LATEX[ch])
        elif ch.isascii():
            out.append(ch)
        else:
            base = "".join(c for c in unicodedata.normalize("NFKD", ch)
                           if not unicodedata.combining(c))
            out.append("".join(_LATEX.get(c, c) if c.isascii() or c in _LATEX else "?"
                               for c in base) or "?")
    return "".join(out)


def latex_cell(text: str) -> str:
    """A rendered cell as LaTeX: ``--`` for a missing value (``-``), else escaped."""
    return "--" if text == "-" else latex_escape(text)
