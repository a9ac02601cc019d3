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
    table = ctx["table3"][0]
    cofe_row = next(r for r in table["rows"] if r[1]["text"] == "yes")
    want = (f"{np.mean(ades):.3f}±{np.std(ades, ddof=1):.3f} / "
            f"{np.mean(fdes):.3f}±{np.std(fdes, ddof=1):.3f}")
    assert cofe_row[3]["text"] == want
    assert cofe_row[3]["bold"] and cofe_row[-2]["bold"]  # CoFE is better: bold
    plain = next(r for r in table["rows"] if r[1]["text"] == "no")
    assert not any(c["bold"] for c in plain)
    assert cofe_row[-1]["text"] == "1.31 / 1.84"  # the paper's linear+CoFE VRNN average


def test_cofe_effect_is_paired_over_agents_with_an_interval(built, grid, tiny_report_ds) -> None:
    ctx, html = built
    (effect,) = ctx["cofe_data"]
    ds = Dataset.open(tiny_report_ds)
    split = ds.split("eth", "test")
    runs = {p.name: rp.Run(p, read_record(p / "result.json").to_dict())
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
    assert "CoFE effect" in html and f"{eth['mean']:+.3f} [" in html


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
    for section in ("Table III", "CoFE effect", "miss rate @2 m", "Ego vs detections",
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
