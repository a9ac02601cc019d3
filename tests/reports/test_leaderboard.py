"""The leaderboard: ranked by average minADE, seeds pooled, the paper's number beside a
reproduced cell, other datasets/profiles/folds grouped apart with the reason on the page,
results/ replaced all at once, injected markup escaped."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from t2fpv_bench.reports import leaderboard as lb
from t2fpv_bench.reports.submissions import load_entries, record_entry, write_entry
from tests.reports.support import make_run


def _submit_all(runs: list[Path], subs: Path) -> None:
    for i, r in enumerate(runs):
        rec, name = record_entry(r)
        write_entry(rec, subs, f"{i}-{name}")


@pytest.fixture(scope="module")
def subs(grid: Path, tiny_report_ds: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    extra = tmp_path_factory.mktemp("extra")
    runs = sorted(grid.iterdir()) + [
        make_run(extra, tiny_report_ds, imputer="smooth", predictor="sgnet", folds=("eth",
                                                                                    "hotel"),
                 base=2.0),
        make_run(extra, tiny_report_ds, folds=("eth", "hotel"), profile="smoke", base=0.1),
        make_run(extra, tiny_report_ds, folds=("eth",), base=0.2),
        make_run(extra, tiny_report_ds, predictor_name="<script>alert(1)</script>",
                 predictor_distribution="evil", folds=("eth", "hotel"), base=1.5),
    ]
    out = tmp_path_factory.mktemp("subs")
    _submit_all(runs, out)
    return out


def test_ranking_seeds_paper_rows_and_groups(subs: Path) -> None:
    groups = lb.build_groups(load_entries(subs))
    main = groups[0]
    assert (main.profile, main.folds) == ("quick", ("eth", "hotel"))
    names = [r.name for r in main.rows]
    assert names[0] == "linear + cofe + vrnn" and names[-1] == "smooth + sgnet"
    assert [r.min_ade for r in main.rows] == sorted(r.min_ade for r in main.rows)
    cofe = main.rows[0]
    assert cofe.seeds == [1, 2] and cofe.kind == "reproduced" and cofe.ade_std is not None
    per_seed = [sum(e.folds[f]["min_ade"] for f in ("eth", "hotel")) / 2 for e in cofe.entries]
    assert cofe.min_ade == pytest.approx(sum(per_seed) / 2)
    evil = next(r for r in main.rows if "script" in r.name)
    assert evil.kind == "run" and evil.cell is None  # not the built-in: no paper number
    table = lb.ranking_table(main)
    paper = [r for r in table.rows if r[2] == "paper"]
    assert len(paper) == 3  # linear+vrnn, linear+cofe+vrnn, smooth+sgnet
    row = table.rows.index(next(r for r in table.rows if r[1] == "linear + cofe + vrnn")) + 1
    assert table.rows[row][2] == "paper" and table.rows[row][-5:-3] == ["1.31", "1.84"]
    others = {(g.profile, g.folds): g for g in groups[1:]}
    assert "another training profile (smoke, not quick)" in " ".join(
        others[("smoke", ("eth", "hotel"))].differs)
    assert "averaged over other folds (eth, not eth, hotel)" in " ".join(
        others[("quick", ("eth",))].differs)


def test_outputs_are_written_and_markup_is_escaped(subs: Path, tmp_path: Path) -> None:
    out = tmp_path / "results"
    lb.write_leaderboard(load_entries(subs), out)
    assert sorted(p.name for p in out.iterdir()) == sorted(lb.OUTPUTS)
    html = (out / "leaderboard.html").read_text()
    assert "<script>alert(1)</script>" not in html and "<script" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "Not ranked together with group 1" in html and "another training profile" in html
    assert "Content-Security-Policy" in html and "http://" not in html.replace(
        "http://www.w3.org", "")
    tex = (out / "table3.tex").read_text()
    assert "\\begin{tabular}" in tex and "SGNet & ours & -- & -- & 2.200/2.200* & --" in tex
    assert "VRNN & paper & 1.51/2.08 & 1.31/1.84 &" in tex
    csv = (out / "leaderboard.csv").read_text().splitlines()
    assert csv[0].startswith("group,rank,entry,kind,seeds,eth minADE")
    data = json.loads((out / "leaderboard.json").read_text())
    assert len(data["groups"]) == 3
    assert "| rank | entry |" in (out / "leaderboard.md").read_text()


def test_results_are_never_half_written(subs: Path, tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / "leaderboard.md").write_text("old")
    (out / "keep.txt").write_text("mine")
    real = lb.render_outputs

    def broken(*a, **k):
        texts = real(*a, **k)
        texts["table3.tex"] = object()  # fails while writing, after other files were written
        return texts

    monkeypatch.setattr(lb, "render_outputs", broken)
    with pytest.raises(TypeError):
        lb.write_leaderboard(load_entries(subs), out)
    assert (out / "leaderboard.md").read_text() == "old"
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "leaderboard.md"]
    assert [p.name for p in tmp_path.iterdir()] == ["results"]  # no temporary left
    monkeypatch.setattr(lb, "render_outputs", real)
    lb.write_leaderboard(load_entries(subs), out)
    assert (out / "keep.txt").read_text() == "mine"
    assert (out / "leaderboard.md").read_text().startswith("# Leaderboard")


def test_the_same_run_twice_is_refused(grid: Path, tmp_path: Path) -> None:
    run = next(iter(sorted(grid.iterdir())))
    rec, name = record_entry(run)
    write_entry(rec, tmp_path, name)
    write_entry(rec, tmp_path, name + "-copy")
    with pytest.raises(lb.EntryError, match="are the same run"):
        lb.build_groups(load_entries(tmp_path))
