"""Tables in every format with a hostile name: one line per row, Markdown without markup, CSV
without formulas, LaTeX in ASCII with its booktabs need stated and ``--`` for missing."""

from __future__ import annotations

import csv
import io
import json
import re

from t2fpv_bench.tables import BOOKTABS_NOTE, Table, csv_text, latex_escape, md_escape

#: A name that is markup in Markdown, a formula in a spreadsheet and breaks lines.
HOSTILE = ('=HYPERLINK("http://evil.example/x","click")\n<img src=http://evil.example/i.png>'
           '![i](http://evil.example/p.png) [l](http://evil.example) *b* `c` | d\u202eZürich')


def _table() -> Table:
    t = Table(["entry", "minADE"], title="ranking")
    t.add(HOSTILE, 1.23456)
    t.add("plain", None)
    return t


def test_markdown_has_no_markup_and_one_line_per_row() -> None:
    md = _table().markdown()
    lines = md.splitlines()
    assert len(lines) == 6  # title, blank, header, rule, two rows
    row = lines[4]
    assert row.startswith("| =HYPERLINK") and row.endswith(" | 1.235 |")
    name = row[2:-len(" | 1.235 |")]
    # every character that would be markup is backslash-escaped: no HTML, link, image,
    # emphasis, code span or cell break is left
    assert re.search(r"(?<!\\)[<>\[\]*`|]", name) is None, name
    assert "http://" not in name  # every scheme's colon escaped: no autolink
    assert "\u202e" not in row and "\\<img src=http\\://" in name and "\\| d" in name
    assert "!\\[i\\](http" in name


def test_csv_defuses_formulas_and_keeps_one_record_per_line() -> None:
    text = _table().csv()
    assert len(text.splitlines()) == 3
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[1][0].startswith("'=HYPERLINK(") and "\n" not in rows[1][0]
    assert rows[1][1] == "1.23456" and rows[2] == ["plain", ""]
    assert csv_text("-0.25") == "-0.25" and csv_text("+3") == "+3"  # numbers stay numbers
    assert csv_text("@SUM(A1)") == "'@SUM(A1)" and csv_text("-1+2") == "'-1+2"


def test_latex_is_ascii_escaped_and_says_it_needs_booktabs() -> None:
    tex = _table().latex()
    assert tex.isascii() and BOOKTABS_NOTE in tex.splitlines()[1]
    assert "\\usepackage{booktabs}" in BOOKTABS_NOTE
    row = tex.splitlines()[6]
    assert "Zurich" in row and "\\textless{}img" in row and "\\textbar{} d" in row
    assert row.endswith("& 1.235 \\\\") and tex.splitlines()[7] == "plain & -- \\\\"
    assert latex_escape("a_b & 5% #1 ±") == "a\\_b \\& 5\\% \\#1 $\\pm$"


def test_text_and_json_keep_the_name() -> None:
    t = _table()
    assert len(t.text().splitlines()) == 5  # no row broken by the newline
    assert json.loads(t.render("json"))["rows"][0][0] == HOSTILE  # JSON escapes by itself
    assert md_escape("a\nb") == "a b"


def test_signed_columns_print_the_sign_and_keep_the_number() -> None:
    # Catches: a difference printed as 0.082 (reads as the same as -0.082 dropped its sign), the
    # sign put on every column, CSV/JSON given text instead of the number.
    t = Table(["method", "error", "change"], signed=["change"])
    t.add("a", 0.5, 0.0821)
    t.add("b", 0.5, -0.0821)
    t.add("c", 0.5, None)
    assert [r[1:] for r in t.text_cells()] == [["0.500", "+0.082"], ["0.500", "-0.082"],
                                              ["0.500", "-"]]
    assert "+0.082" in t.text() and "+0.082" in t.markdown() and "+0.082" in t.latex()
    assert list(csv.reader(io.StringIO(t.csv())))[1] == ["a", "0.5", "0.0821"]
    assert t.to_dict()["rows"][1] == ["b", 0.5, -0.0821]
