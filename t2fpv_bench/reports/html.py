"""HTML output: the jinja2 environment (autoescape on for everything), tables as template data,
and pages written atomically.

Every value that reaches a page goes through jinja2's autoescape; the only markup inserted
unescaped is the SVG that :mod:`t2fpv_bench.reports.figures` renders (matplotlib escapes the
text it writes, and labels are passed to it as plain text).  Pages carry a Content Security
Policy that allows no script, no network and no external resource at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from t2fpv_bench.atomic import write_bytes_atomic
from t2fpv_bench.tables import Table

#: The pages' Content Security Policy: inline styles and data: images only, nothing else.
CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:; base-uri 'none'; " \
      "form-action 'none'"


@lru_cache(maxsize=1)
def environment() -> Any:
    """The jinja2 environment over ``reports/templates`` (autoescape for every template,
    undefined variables are errors)."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("t2fpv_bench.reports", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.globals["csp"] = CSP
    env.filters["wbr"] = break_after_slash
    return env


def break_after_slash(text: str) -> Any:
    """``text`` escaped, with a line-break opportunity (``<wbr>``) after every ``/``, so that a
    ``minADE/minFDE`` cell may wrap rather than widen its table past the page."""
    from markupsafe import Markup, escape

    return Markup("/<wbr>").join(escape(part) for part in str(text).split("/"))


@dataclass
class HtmlTable:
    """A :class:`~t2fpv_bench.tables.Table` with per-cell emphasis, ready for a template:
    ``bold`` holds ``(row, column)`` indices; ``id`` is the element id of the table;
    ``paper_rows`` the indices of rows that hold the paper's numbers (shown apart)."""

    table: Table
    bold: set[tuple[int, int]] = field(default_factory=set)
    id: str = ""
    paper_rows: list[int] = field(default_factory=list)

    def context(self) -> dict[str, Any]:
        """Title, columns, rows of ``{"text", "bold", "num"}`` cells, paper rows and notes."""
        t = self.table
        align = t.column_align()
        rows = [[{"text": text, "bold": (i, j) in self.bold, "num": align[j] == "r"}
                 for j, text in enumerate(r)] for i, r in enumerate(t.text_cells())]
        return {"id": self.id, "title": t.title, "columns": [str(c) for c in t.columns],
                "num": [a == "r" for a in align], "rows": rows, "notes": list(t.notes),
                "paper_rows": list(self.paper_rows)}


def render(template: str, **context: Any) -> str:
    """Render ``template`` (a file of ``reports/templates``) with ``context``."""
    return environment().get_template(template).render(**context)


def write_page(path: str | Path, html: str) -> Path:
    """Write ``html`` to ``path`` atomically (UTF-8)."""
    path = Path(path)
    write_bytes_atomic(path, html.encode("utf-8"))
    return path
