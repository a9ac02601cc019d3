"""The HTML report: Table III layout with mean ± std over seeds and the better CoFE row in bold,
the CoFE effect paired over the same agents with a bootstrap interval, per-agent miss rate,
inline SVG figures, escaping, refusals, and no import of the training code."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.errors import SubmissionError
from t2fpv_bench.reports import report as rp
from t2fpv_bench.reports.agents import bootstrap_mean, fold_errors
from t2fpv_bench.reports.methods import Run
from t2fpv_bench.runs.record import read_record
from tests.reports.support import make_run

PACKAGE = Path(rp.__file__).resolve().parent


@pytest.fixture(scope="module")
def built(grid: Path, tiny_report_ds: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("report") / "report.html"
    ctx = rp.write_report([grid], out, Dataset.open(tiny_report_ds), scenes=["hotel:3"])
    return ctx, out.read_text()


def test_table3_cells_are_mean_and_std_over_seeds(built, grid: Path) -> None:
    ctx, html = built
    runs = [read_record(p / "result.json").to_dict() for p in sorted(grid.iterdir())
            if "cofe" in p.name]
    ades = [r["folds"]["eth"]["test"]["min_ade"] for r in runs]
    fdes = [r["folds"]["eth"]["test"]["min_fde"] for r in runs]
    table = ctx["table3_folds"][0]
    cofe_row = next(r for r in table["rows"] if r[1]["text"] == "CoFE")
    want = (f"{np.mean(ades):.3f}±{np.std(ades, ddof=1):.3f} / "
            f"{np.mean(fdes):.3f}±{np.std(fdes, ddof=1):.3f}")
    assert cofe_row[3]["text"] == want
    assert cofe_row[3]["bold"] and cofe_row[-2]["bold"]  # CoFE is better: bold
    plain = next(r for r in table["rows"] if r[1]["text"] == "none")
    assert not any(c["bold"] for c in plain)
    assert cofe_row[-1]["text"] == "1.31 / 1.84"  # the paper's linear+CoFE VRNN average


def test_per_fold_detail_names_each_corrector_and_bolds_the_lowest(tiny_report_ds,
                                                                   tmp_path) -> None:
    from t2fpv_bench.reports.methods import collect_runs, group_methods
    from t2fpv_bench.reports.sections import table3_tables

    make_run(tmp_path, tiny_report_ds, corrector=None, base=1.0)
    make_run(tmp_path, tiny_report_ds, corrector="cofe", base=1.2)  # -0.3: 0.9
    make_run(tmp_path, tiny_report_ds, corrector="egofix", base=1.0)  # -0.3: 0.7
    (table,) = table3_tables(group_methods(collect_runs([tmp_path])))
    rows = {r[1]: r for r in table.table.rows}
    # Catches: an EgoFix row labelled "CoFE: yes" (a corrector flag, not its name), the bold
    # going to every row with a corrector, or to the better of a pair instead of the lowest.
    assert set(rows) == {"none", "CoFE", "egofix"}
    index = {r[1]: i for i, r in enumerate(table.table.rows)}
    assert (index["egofix"], 3) in table.bold
    assert (index["CoFE"], 3) not in table.bold and (index["none"], 3) not in table.bold


def test_cofe_effect_is_paired_over_agents_with_an_interval(built, grid, tiny_report_ds) -> None:
    ctx, html = built
    (effect,) = ctx["cofe_data"]
    ds = Dataset.open(tiny_report_ds)
    split = ds.split("eth", "test")
    runs = {p.name: Run(p, read_record(p / "result.json").to_dict())
            for p in grid.iterdir()}
    diffs = []
    for seed in (1, 2):
        a = runs[f"linear-none-vrnn-quick-seed{seed}"]
        b = runs[f"linear-cofe-vrnn-quick-seed{seed}"]
        diffs.append(fold_errors(b.dir, b.folds["eth"], split).ade
                     - fold_errors(a.dir, a.folds["eth"], split).ade)
    d = np.mean(diffs, axis=0)
    eth = effect["folds"]["eth"]
    assert effect["seeds"] == [1, 2] and eth["agents"] == split.num_agents
    assert eth["mean"] == pytest.approx(float(d.mean()))
    assert eth["lo"] < eth["mean"] < eth["hi"] < 0  # CoFE helps, the interval excludes 0
    assert eth["hi"] - eth["lo"] < 0.05
    assert "Corrector effect" in html and f"{eth['mean']:+.3f} [" in html


def test_bootstrap_is_deterministic_and_covers_the_spread() -> None:
    rng = np.random.default_rng(0)
    scene = np.repeat(np.arange(400), 3)
    d = rng.normal(0.2, 1.0, scene.size)
    a = bootstrap_mean({"eth": (d, scene), "hotel": (d[::-1], scene)})
    b = bootstrap_mean({"eth": (d, scene), "hotel": (d[::-1], scene)})
    assert a == b
    se = d.std() / np.sqrt(d.size)
    width = a["folds"]["eth"]["hi"] - a["folds"]["eth"]["lo"]
    assert 2.5 * se < width < 6 * se  # ~ 2 x 1.96 standard errors
    assert a["average"]["mean"] == pytest.approx(d.mean())


def test_page_has_every_section_and_inline_svg_only(built) -> None:
    ctx, html = built
    for section in ("Table III", "Corrector effect", "miss rate @2 m", "Ego vs detections",
                    "missing-history slice", "History error before and after", "Dataset card",
                    "beside the paper&#39;s Table IV", "Provenance", "test scene hotel:3"):
        assert section in html, section
    assert len(re.findall(r"<svg\b", html)) == 2
    assert "<script" not in html and "<img" not in html and "<link" not in html
    assert not re.search(r"(src|href)=\"(https?:)?//", html)
    miss = ctx["errors"]["rows"][0][-1]["text"]
    assert miss != "-"  # per-agent miss rate computed


def test_injected_names_render_as_text(grid, tiny_report_ds, tmp_path) -> None:
    run = make_run(tmp_path, tiny_report_ds, predictor_name="<script>alert(1)</script>",
                   predictor_distribution="evil", folds=("eth",))
    out = tmp_path / "r.html"
    rp.write_report([run], out, Dataset.open(tiny_report_ds))
    html = out.read_text()
    assert "<script" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html


def test_refusals(grid, tiny_report_ds, tmp_path) -> None:
    ds = Dataset.open(tiny_report_ds)
    with pytest.raises(rp.ReportError, match="has 168 scenes"):
        rp.build_report([grid], ds, scenes=["eth:100000"])
    with pytest.raises(rp.ReportError, match="expected FOLD:INDEX"):
        rp.build_report([grid], ds, scenes=["mars:1"])
    with pytest.raises(rp.ReportError, match="holds no run"):
        rp.build_report([tmp_path])
    run = make_run(tmp_path / "x", tiny_report_ds, folds=("eth",))
    with open(run / "predictions" / "eth.npz", "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(SubmissionError, match="differs from the record"):
        rp.build_report([run], ds)


def test_reports_never_import_the_training_code() -> None:
    banned = ("t2fpv_bench.training", "t2fpv_bench.runs.stages", "t2fpv_bench.runs.fold",
              "t2fpv_bench.runs.execute", "t2fpv_bench.runs.imputation", "t2fpv_bench.pipeline")
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for n in names:  # profiles and provenance are what records name, not training
                assert n in ("t2fpv_bench.training.profiles", "t2fpv_bench.training.provenance"
                             ) or not n.startswith(banned), f"{path.name} imports {n}"


def test_trajectory_panels_use_recorded_histories(tiny_report_ds, tmp_path) -> None:
    from t2fpv_bench.dataset.npzio import write_npz
    from t2fpv_bench.interp import fill_linear

    ds = Dataset.open(tiny_report_ds)
    split = ds.split("eth", "test")
    a = split.arrays
    make_run(tmp_path, tiny_report_ds, folds=("eth",))
    cofe = make_run(tmp_path, tiny_report_ds, corrector="cofe", folds=("eth",))
    final = (np.asarray(a["gt_hist"]) + 0.05).astype(np.float32)
    imputed = (np.asarray(a["gt_hist"]) + 0.5).astype(np.float32)
    (cofe / "histories").mkdir()
    write_npz(cofe / "histories" / "eth.npz", {"imputed": imputed, "final": final})
    methods = rp.group_methods(rp.collect_runs([tmp_path]))
    panels, notes = rp.scene_panels(methods, ds, "eth", 7, rp.AgentCache(ds))
    r0, r1 = int(a["scene_start"][7]), int(a["scene_start"][8])
    by = {p.label.split(" (")[0]: p for p in panels}
    np.testing.assert_array_equal(by["linear + cofe + vrnn"].corrected, final[r0:r1])
    np.testing.assert_array_equal(by["linear + cofe + vrnn"].imputed, imputed[r0:r1])
    # without recorded histories, the built-in linear imputer's fill is drawn, no correction
    want = fill_linear(np.asarray(a["obs"][r0:r1]), np.asarray(a["valid"][r0:r1]))
    np.testing.assert_allclose(by["linear + vrnn"].imputed, want)
    assert by["linear + vrnn"].corrected is None and notes == []


# --- the statistics: clusters, level, seeds, pairing, miss rate --------------------------------

def test_bootstrap_resamples_clusters_not_agents() -> None:
    # 40 clusters of 25 identical rows: only the 40 cluster values vary, so the interval's
    # width is ~2 x 1.96 cluster-level standard errors (resampling rows would give 1/5 of it;
    # a 90 % interval 2 x 1.645)
    v = np.random.default_rng(3).normal(0.0, 1.0, 40)
    cluster = np.repeat(np.arange(40), 25)
    out = bootstrap_mean({"eth": (v[cluster], cluster)})
    eth = out["folds"]["eth"]
    se = v.std() / np.sqrt(40)
    assert 3.6 * se < eth["hi"] - eth["lo"] < 4.3 * se
    assert eth["mean"] == pytest.approx(v.mean()) and eth["clusters"] == 40
    assert out["level"] == 0.95 and out["unit"] == "block"


def test_bootstrap_carries_the_spread_over_seeds() -> None:
    # every row of seed 1 differs by 0.1, of seed 2 by 0.3: no spread over agents, so the
    # interval is the seeds' alone; resampling the two seeds gives means 0.1, 0.2 or 0.3 with
    # chances 1/4, 1/2, 1/4, so the 2.5 and 97.5 percentiles are exactly 0.1 and 0.3
    cluster = np.repeat(np.arange(30), 4)
    d = np.stack([np.full(120, 0.1), np.full(120, 0.3)])
    eth = bootstrap_mean({"eth": (d, cluster)})["folds"]["eth"]
    assert eth["lo"] == pytest.approx(0.1) and eth["hi"] == pytest.approx(0.3)
    assert eth["mean"] == pytest.approx(0.2) and eth["seeds"] == 2


def test_time_blocks_and_pedestrians_by_hand() -> None:
    from t2fpv_bench.reports.agents import _dense, time_blocks

    # file 0 steps by 10 frames (blocks of 200), file 1 by 6 (blocks of 120)
    files = np.array([0, 0, 0, 0, 1, 1, 1])
    starts = np.array([0, 10, 200, 390, 5, 11, 125])
    assert time_blocks(files, starts).tolist() == [0, 0, 1, 1, 2, 2, 3]
    assert _dense(files, np.array([7, 3, 7, 3, 7, 7, 1])).tolist() == [1, 0, 1, 0, 3, 3, 2]


def test_cofe_table_states_the_level_and_unit(built) -> None:
    ctx, html = built
    (effect,) = ctx["cofe_data"]
    assert effect["level"] == 0.95 and effect["unit"] == "block"
    assert "[95 % interval]" in ctx["cofe"]["title"]
    assert "8 s time blocks" in " ".join(ctx["cofe"]["notes"])


def _shuffle_predictions(run: Path, fold: str) -> None:
    """Rewrite the fold's predictions file with its rows in another order (same content)."""
    import json

    from t2fpv_bench.predictions import read_predictions, write_predictions
    from t2fpv_bench.raw import sha256_file

    path = run / "predictions" / f"{fold}.npz"
    p = read_predictions(path)
    perm = np.random.default_rng(0).permutation(p.pred.shape[0])
    write_predictions(path, {k: np.asarray(v)[perm] for k, v in p.keys.items()}, p.pred[perm])
    rec = json.loads((run / "result.json").read_text())
    rec["folds"][fold]["predictions_sha256"] = sha256_file(path)
    (run / "result.json").write_text(json.dumps(rec))


def test_paired_rows_are_matched_by_agent_id_not_position(tiny_report_ds, tmp_path) -> None:
    ds = Dataset.open(tiny_report_ds)
    split = ds.split("eth", "test")
    a = make_run(tmp_path, tiny_report_ds, folds=("eth",))
    b = make_run(tmp_path, tiny_report_ds, corrector="cofe", folds=("eth",))
    before = fold_errors(b, read_record(b / "result.json").to_dict()["folds"]["eth"], split)
    _shuffle_predictions(b, "eth")
    after = fold_errors(b, read_record(b / "result.json").to_dict()["folds"]["eth"], split)
    np.testing.assert_array_equal(after.ade, before.ade)
    # in make_run the CoFE run is 0.3 m better on every agent, up to jitters of 0.05
    ctx = rp.build_report([a, b], ds)
    eth = ctx["cofe_data"][0]["folds"]["eth"]
    assert -0.35 < eth["lo"] <= eth["mean"] <= eth["hi"] < -0.25


def test_miss_rate_counts_final_errors_over_2_m() -> None:
    from t2fpv_bench.reports.agents import AgentErrors

    z = np.zeros(4, dtype=np.int64)
    e = AgentErrors("eth", ade=np.array([1.0, 1.5, 3.0, 0.5]),
                    fde=np.array([2.5, 2.1, 3.0, 0.5]), scene=z, block=z, pedestrian=z)
    assert e.miss_rate() == 0.75  # minFDE over 2 m: rows 0, 1, 2 (minADE would give 0.25)


# --- labels and layout --------------------------------------------------------------------------

def test_table3_layout_is_predictor_rows_by_imputer_cofe_columns(built, grid) -> None:
    ctx, html = built
    layout = ctx["table3"][0]
    assert layout["columns"] == ["predictor", "source", "linear", "linear+CoFE", "smooth",
                                 "smooth+CoFE", "NAOMI", "NAOMI+CoFE"]
    ours, paper = layout["rows"]
    assert layout["paper_rows"] == [1] and paper[1]["text"] == "paper"
    assert [c["text"] for c in paper[2:]] == ["1.51/2.08", "1.31/1.84", "1.76/2.65",
                                              "1.35/1.89", "1.39/1.97", "1.25/1.73"]
    recs = [read_record(p / "result.json").to_dict() for p in sorted(grid.iterdir())
            if "cofe" in p.name]
    ade = np.mean([np.mean([r["folds"][f]["test"]["min_ade"] for f in ("eth", "hotel")])
                   for r in recs])
    fde = np.mean([np.mean([r["folds"][f]["test"]["min_fde"] for f in ("eth", "hotel")])
                   for r in recs])
    # two folds only: marked in the cell, and the note says over which
    assert ours[3]["text"] == f"{ade:.3f}/{fde:.3f}*" and ours[4]["text"] == "-"
    assert "* average over eth, hotel only" in layout["notes"][0]
    assert '<tr class="paper">' in html


def test_history_error_is_over_detection_rows(tiny_report_ds, tmp_path) -> None:
    from t2fpv_bench.dataset.npzio import write_npz

    ds = Dataset.open(tiny_report_ds)
    run = make_run(tmp_path, tiny_report_ds, folds=("eth",))
    a = ds.split("eth", "test").arrays
    hist = np.asarray(a["gt_hist"], np.float64).copy()
    hist[~np.asarray(a["is_ego"]), :, 0] += 0.1  # detections 0.1 m off, egos exact
    (run / "histories").mkdir()
    write_npz(run / "histories" / "eth.npz", {"imputed": hist.astype(np.float32),
                                               "final": hist.astype(np.float32)})
    t = rp.build_report([run], ds)["history"]
    assert "over detection rows" in t["title"]
    row = [c["text"] for c in t["rows"][0]]
    assert row[2] == "0.100" and row[4] == "0.100"  # over all rows the egos' zeros dilute it
    plain = rp.build_report([run])["history"]  # no dataset: the record's all-row numbers
    assert "over all rows, ego rows included" in plain["title"]


def test_paper_cell_only_for_faithful_plugins_in_every_table(tiny_report_ds, tmp_path) -> None:
    import json

    from t2fpv_bench.raw import FOLDS

    plain = make_run(tmp_path / "a", tiny_report_ds, folds=FOLDS)
    opts = make_run(tmp_path / "b", tiny_report_ds, folds=FOLDS)
    rec = json.loads((opts / "result.json").read_text())
    rec["plugin_options"]["predictor"] = {"noise": "gaussian"}
    (opts / "result.json").write_text(json.dumps(rec))
    assert rp.build_report([plain])["summary"].rows[0][-2:] == ["1.51", "2.08"]  # 5 folds
    ctx = rp.build_report([opts])
    assert ctx["summary"].rows[0][-2:] == [None, None]  # the summary (text table): no paper
    assert ctx["table3_folds"][0]["rows"][0][-1]["text"] == "-"  # nor the page
    assert all(r[1]["text"] != "paper" for r in ctx["table3"][0]["rows"])


def test_no_paper_number_beside_a_partial_average(built) -> None:
    ctx, _ = built  # eth and hotel only
    assert all(r[-2:] == [None, None] for r in ctx["summary"].rows)
    assert "5-fold averages" in ctx["summary"].notes[0]


def test_every_table_is_exported_with_three_decimals(built) -> None:
    ctx, _ = built
    titles = [t.title for t in ctx["tables"]]
    for want in ("runs in the report", "Table III layout", "per fold", "Corrector effect",
                 "miss rate", "ego vs detections", "missing history", "history error"):
        assert any(want in t for t in titles), want
    text = "\n".join(t.cell(v) for t in ctx["tables"] for r in t.rows for v in r)
    numbers = re.findall(r"(?<![\d.])\d+\.\d+(?![\d.])", text)
    from t2fpv_bench.reports.paper import PAPER_TABLE_III

    paper = {f"{v:.2f}" for pair in PAPER_TABLE_III.values() for v in pair}
    assert numbers and all(len(n.split(".")[1]) == 3 or n in paper for n in numbers)


def test_report_command_prints_every_table(grid, tiny_report_ds, tmp_path, capsys) -> None:
    from t2fpv_bench import cli

    assert cli.main(["report", str(grid), "--dataset", str(tiny_report_ds), "--out",
                     str(tmp_path / "r.html"), "--format", "csv"]) == 0
    out = capsys.readouterr().out
    for title in ("runs in the report", "Table III layout", "per fold", "Corrector effect",
                  "by fraction of missing history points", "history error"):
        assert any(line.strip('"').startswith(title) or title in line.split(",")[0]
                   for line in out.splitlines()), title
