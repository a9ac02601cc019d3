"""The report's "does a better history give a better prediction" table: rows split by missing
history points, the paired changes of history error and minADE per group, and the rank
correlation of the two changes, checked against a direct computation."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.dataset.npzio import write_npz
from t2fpv_bench.reports import report as rp
from t2fpv_bench.reports.agents import fold_errors
from t2fpv_bench.reports.history_effect import missing_point_error
from t2fpv_bench.reports.sections import AgentCache
from t2fpv_bench.runs.record import read_record


def test_missing_point_error_averages_only_missing_points() -> None:
    gt = np.zeros((3, 8, 2))
    hist = np.zeros((3, 8, 2))
    hist[:, :, 0] = 5.0  # every point 5 m off ...
    valid = np.ones((3, 8), dtype=bool)
    valid[0, :2] = False
    hist[0, :2, 0] = 1.0  # ... but row 0's two missing points only 1 m
    valid[2] = False
    # Catches: the mean over every point of the row (5 m, or 4 m for row 0), or a row without a
    # missing point scored as 0 instead of left out.
    got = missing_point_error(hist, gt, valid)
    assert got[0] == pytest.approx(1.0) and np.isnan(got[1]) and got[2] == pytest.approx(5.0)


def _with_histories(src: Path, dst: Path, ds: Dataset, offset) -> Path:
    """A copy of run ``src`` whose recorded final histories are the GT plus ``offset(rows)`` [A]
    metres in x on every missing point (complete rows: the GT)."""
    run = dst / src.name
    shutil.copytree(src, run)
    for fold in read_record(run / "result.json").folds:
        a = ds.split(fold, "test").arrays
        hist = np.array(a["gt_hist"], dtype=np.float32)
        missing = ~np.asarray(a["valid"], dtype=bool)
        hist[..., 0] += np.where(missing, offset(run, fold)[:, None], 0.0).astype(np.float32)
        write_npz(run / "histories" / f"{fold}.npz", {"imputed": hist, "final": hist})
    return run


def test_history_and_prediction_changes_per_row_group(grid, tiny_report_ds, tmp_path) -> None:
    ds = Dataset.open(tiny_report_ds)
    without = grid / "linear-none-vrnn-quick-seed1"
    with_ = grid / "linear-cofe-vrnn-quick-seed1"

    def d_ade(fold: str) -> np.ndarray:
        split = ds.split(fold, "test")
        a, b = (fold_errors(r, read_record(r / "result.json").folds[fold].to_dict(), split)
                for r in (without, with_))
        return b.ade - a.ade

    a_run = _with_histories(without, tmp_path, ds, lambda r, f: np.full(
        ds.split(f, "test").num_agents, 1.0))
    # with: 1 m + 2 x the row's minADE change, so the history change is twice the minADE change
    b_run = _with_histories(with_, tmp_path, ds, lambda r, f: 1.0 + 2 * d_ade(f))
    ctx = rp.build_report([a_run, b_run], ds)
    (item,) = ctx["history_effect_data"]
    assert (item["with"], item["against"]) == ("cofe", None)
    for fold in ("eth", "hotel"):
        split = ds.split(fold, "test")
        missing = ~np.asarray(split.arrays["valid"], dtype=bool).all(axis=1)
        d = d_ade(fold)
        got = item["folds"][fold]
        # Catches: the groups swapped (missing vs complete rows), the sign flipped (against
        # minus with), the history change taken over every point (diluted by the exact ones),
        # the correlation taken over all rows (the complete rows' zero history change).
        assert 0 < got["rows_missing"] < split.num_agents
        assert got["rows_missing"] == int(missing.sum())
        assert got["ade_missing"]["mean"] == pytest.approx(float(d[missing].mean()))
        assert got["ade_complete"]["mean"] == pytest.approx(float(d[~missing].mean()))
        assert got["hist"]["mean"] == pytest.approx(2 * float(d[missing].mean()), abs=1e-5)
        assert got["rho"] == pytest.approx(1.0)
        assert got["complete_changed"] == 0
    rp.write_report([a_run, b_run], tmp_path / "r.html", ds)
    html = (tmp_path / "r.html").read_text()
    assert "Does a better history give a better prediction?" in html
    assert f"{item['folds']['eth']['ade_missing']['mean']:+.3f} [" in html


class _Split:
    def __init__(self, arrays: dict[str, np.ndarray]):
        self.arrays = arrays

    def scored(self, subset):
        return self


class _Agents(AgentCache):
    """An AgentCache over given split arrays and recorded histories (the same for every fold,
    or per fold with ``by_fold``: fold -> (arrays, histories))."""

    def __init__(self, arrays: dict[str, np.ndarray] | None = None,
                 hist: dict[str, np.ndarray] | None = None, by_fold: dict | None = None):
        by_fold = by_fold or {}
        super().__init__(type("D", (), {"split": lambda _, fold, part: _Split(
            by_fold[fold][0] if fold in by_fold else arrays)})())
        self._hist, self._by_fold = hist, by_fold

    def histories(self, run, fold):
        return self._by_fold[fold][1] if fold in self._by_fold else self._hist


def test_position_table_splits_the_missing_points_by_place() -> None:
    from t2fpv_bench.metrics import history_positions
    from t2fpv_bench.reports.methods import Method, Run
    from t2fpv_bench.reports.sections import position_table

    valid = np.ones((4, 8), dtype=bool)
    valid[0, :2] = False  # before the first observed point
    valid[1, 3:5] = False  # a gap
    valid[2, 6:] = False  # after the last observed point
    is_ego = np.array([False, False, False, True])
    gt = np.zeros((4, 8, 2), dtype=np.float32)
    pos = history_positions(valid)
    imputed, final = gt.copy(), gt.copy()
    imputed[..., 0] += np.where(pos > 0, 1.0, 0.0)
    final[..., 0] += np.select([pos == 1, pos == 2, pos == 3], [0.1, 0.2, 0.3], 0.0)
    agents = _Agents({"gt_hist": gt, "valid": valid, "is_ego": is_ego},
                     {"imputed": imputed, "final": final})
    run = Run(Path("r"), {"seed": 1, "folds": {"eth": {"scored_subset": None}}})
    corrected = Method("k", "vrnn", "linear", "cofe", "fast", [run])
    plain = Method("k0", "vrnn", "linear", None, "fast", [run])
    table = position_table([plain, corrected], agents)
    (row,) = table.rows  # only methods with a corrector; one fold: no average row
    # Catches: the places swapped (before first vs after last), imputed and final swapped, the
    # change's sign flipped, a method without a corrector listed.
    assert row[:3] == ["linear + cofe + vrnn", "fast", "eth"]
    assert row[3:] == pytest.approx([1.0, 0.1, -0.9, 1.0, 0.2, -0.8, 1.0, 0.3, -0.7])
    # Catches: a change printed without its sign (only the change columns carry one).
    (printed,) = table.text_cells()
    assert printed[3:] == ["1.000", "0.100", "-0.900", "1.000", "0.200", "-0.800", "1.000",
                           "0.300", "-0.700"]
    corrected_up = Method("k", "vrnn", "linear", "cofe", "fast", [run])
    worse = _Agents({"gt_hist": gt, "valid": valid, "is_ego": is_ego},
                    {"imputed": final, "final": imputed})
    (printed,) = position_table([corrected_up], worse).text_cells()
    assert printed[5] == "+0.900"
    # Two folds: a row per fold, then their plain average.
    two = Run(Path("r2"), {"seed": 1, "folds": {f: {"scored_subset": None}
                                                for f in ("eth", "hotel")}})
    arrays = {"gt_hist": gt, "valid": valid, "is_ego": is_ego}
    per_fold = _Agents(by_fold={"eth": (arrays, {"imputed": imputed, "final": final}),
                                "hotel": (arrays, {"imputed": imputed * 3, "final": final})})
    rows = position_table([Method("k2", "vrnn", "linear", "cofe", "fast", [two])],
                          per_fold).rows
    # Catches: the folds' rows swapped or averaged, the average row missing or taken over the
    # pooled points instead of the fold means.
    assert [r[2] for r in rows] == ["eth", "hotel", "Avg"]
    assert rows[1][3:6] == pytest.approx([3.0, 0.1, -2.9])
    assert rows[2][3:6] == pytest.approx([2.0, 0.1, -1.9])
