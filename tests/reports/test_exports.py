"""The leaderboard's exports: a hostile entry name is inert in every format (HTML, Markdown,
CSV, LaTeX), the group title is escaped by the template, the JSON has ``seeds`` and
``entries`` as lists aligned with the ranked rows (paper rows apart), ``--format csv`` prints
``leaderboard.csv`` and ``--format json`` ``leaderboard.json``, and the output does not
depend on how the entries directory is spelled."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports import leaderboard as lb
from t2fpv_bench.reports.html import render
from t2fpv_bench.reports.submissions import load_entries, record_entry, write_entry
from tests.reports.support import make_run

#: A predictor name that is markup in HTML and Markdown, a formula in a spreadsheet, and
#: special in LaTeX.
EVIL = ('=HYPERLINK("http://evil.example","x")<img src=http://evil.example/i.png>'
        '![p](http://evil.example/p.png)|_%&Zürich')


@pytest.fixture(scope="module")
def subs(grid: Path, tiny_report_ds: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    extra = tmp_path_factory.mktemp("exports-runs")
    # a 5-fold group (the Table III layout and the paper's numbers stand only beside 5-fold
    # averages): linear + vrnn over two seeds and the hostile predictor
    five = [make_run(extra, tiny_report_ds, seed=s, folds=FOLDS, base=1.1) for s in (1, 2)]
    evil = make_run(extra, tiny_report_ds, predictor_name=EVIL, predictor_distribution="evil",
                    folds=FOLDS, base=1.5)
    out = tmp_path_factory.mktemp("exports-subs")
    for i, run in enumerate([*sorted(grid.iterdir()), *five, evil]):
        rec, _ = record_entry(run)
        write_entry(rec, out, f"entry-{i}")
    return out


@pytest.fixture(scope="module")
def results(subs: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("exports") / "results"
    lb.write_leaderboard(load_entries(subs), out, source=str(subs))
    return out


def test_markdown_shows_the_name_as_text(results: Path) -> None:
    md = (results / "leaderboard.md").read_text()
    row = next(line for line in md.splitlines() if "HYPERLINK" in line and "| run |" in line)
    assert re.search(r"(?<!\\)[<>\[\]|]", row.split(" | ")[1]) is None  # all escaped
    assert "<img" not in md.replace("\\<img", "") and "](" not in md.replace("\\](", "")


def test_csv_has_no_formula_cell(results: Path) -> None:
    rows = list(csv.reader(io.StringIO((results / "leaderboard.csv").read_text())))
    names = [r[2] for r in rows[1:]]
    evil = next(n for n in names if "HYPERLINK" in n)
    assert evil.startswith("linear + =HYPERLINK")  # the label starts with the imputer
    assert all(not c.startswith(("=", "+", "-", "@")) or re.fullmatch(r"[+-]?[\d.e+-]+", c)
               for r in rows for c in r)
    # a name that starts with "=" is defused
    assert lb.Table(["n"], rows=[["=1+1"]]).csv().splitlines()[1] == "'=1+1"


def test_latex_is_ascii_with_the_name_escaped(results: Path) -> None:
    tex = (results / "table3.tex").read_text()
    assert tex.isascii() and "\\usepackage{booktabs}" in tex
    assert "\\textless{}img" in tex and "\\textbar{}\\_\\%\\&Zurich" in tex
    assert " -- " in tex  # missing cells


def test_html_escapes_names_and_the_group_title(results: Path) -> None:
    html = (results / "leaderboard.html").read_text()
    assert "<img" not in html and "&lt;img src=http://evil.example/i.png&gt;" in html
    title = '<b id="t">stale</b>'
    page = render("leaderboard.html", groups=[{
        "index": 1, "title": title, "differs": [title], "stale": None, "profile": "p",
        "table": {"id": "g", "title": "", "columns": [], "num": [], "rows": [], "notes": [],
                  "paper_rows": []}, "paper_rows": [], "table3": None, "stored": [],
        "stored_columns": [], "stored_notes": [], "comparison": None,
        "comparison_note": None}],
        source="subs", version="0", outputs=["x"])
    assert title not in page and "Group 1: &lt;b id=&#34;t&#34;&gt;stale&lt;/b&gt;" in page


def test_json_rows_carry_lists_aligned_with_entries(results: Path) -> None:
    data = json.loads((results / "leaderboard.json").read_text())
    g = next(g for g in data["groups"] if len(g["folds"]) == 5)
    plain = next(r for r in g["rows"] if r["entry"] == "linear + vrnn")
    assert plain["seeds"] == [1, 2] and len(plain["entries"]) == 2
    assert all(len(r["entries"]) == max(len(r["seeds"]), 1) for r in g["rows"])
    assert [r["rank"] for r in g["rows"]] == list(range(1, len(g["rows"]) + 1))
    (paper,) = g["paper_rows"]  # apart from the ranked rows, beside linear + vrnn
    assert paper["beside_rank"] == plain["rank"]
    assert (paper["min_ade"], paper["min_fde"]) == (1.51, 2.08)
    partial = next(g for g in data["groups"] if g["folds"] == ["eth", "hotel"])
    assert partial["paper_rows"] == []  # never beside a partial average


def test_cli_formats_print_the_written_files(subs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "results"
    assert cli.main(["leaderboard", str(subs), "--out", str(out), "--format", "csv"]) == 0
    assert capsys.readouterr().out == (out / "leaderboard.csv").read_text()
    assert cli.main(["leaderboard", str(subs), "--out", str(out), "--format", "json",
                     "--force"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(
        (out / "leaderboard.json").read_text())


def test_output_does_not_depend_on_the_path_spelling(subs: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    lb.write_leaderboard(load_entries(subs), a, source="submissions")
    lb.write_leaderboard(load_entries(Path(f"{subs}/")), b, source="submissions/")
    for name in lb.OUTPUTS:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
