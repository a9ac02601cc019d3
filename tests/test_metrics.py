"""Metrics equal a direct loop transcription of the definitions of docs/reference.md, "Metrics"."""

from __future__ import annotations

import math

import numpy as np
import pytest

from t2fpv_bench.metrics import (
    MetricInputError,
    fold_average,
    history_error,
    min_ade_fde,
    missing_fraction,
    summarize,
)


def _loop_min_ade_fde(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, k = pred.shape[:2]
    ade = np.zeros(a)
    fde = np.zeros(a)
    for i in range(a):
        best_ade = math.inf
        best_fde = math.inf
        for j in range(k):
            errs = [
                math.hypot(pred[i, j, t, 0] - gt[i, t, 0], pred[i, j, t, 1] - gt[i, t, 1])
                for t in range(12)
            ]
            best_ade = min(best_ade, sum(errs) / 12)
            best_fde = min(best_fde, errs[-1])
        ade[i] = best_ade
        fde[i] = best_fde
    return ade, fde


@pytest.mark.parametrize("k", [1, 3, 20])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_min_ade_fde_equals_loop(k: int, dtype: type) -> None:
    rng = np.random.default_rng(k)
    pred = (rng.normal(size=(37, k, 12, 2)) * 2).astype(dtype)
    gt = (rng.normal(size=(37, 12, 2)) * 2).astype(np.float32)
    ade, fde = min_ade_fde(pred, gt, chunk=5)  # several chunks, last one partial
    ref_ade, ref_fde = _loop_min_ade_fde(pred.astype(np.float64), gt.astype(np.float64))
    np.testing.assert_allclose(ade, ref_ade, rtol=0, atol=1e-6)
    np.testing.assert_allclose(fde, ref_fde, rtol=0, atol=1e-6)
    assert ade.shape == (37,) and ade.dtype == np.float64


def test_minima_over_k_are_independent() -> None:
    gt = np.zeros((1, 12, 2))
    pred = np.zeros((1, 2, 12, 2))
    pred[0, 0, :, 0] = 1.0  # sample 0: ADE 1, FDE 1
    pred[0, 1, :11, 0] = 0.5  # sample 1: ADE (11 * 0.5 + 3) / 12, FDE 3
    pred[0, 1, 11, 0] = 3.0
    ade, fde = min_ade_fde(pred, gt)
    assert ade[0] == pytest.approx((11 * 0.5 + 3) / 12)  # best ADE from sample 1
    assert fde[0] == pytest.approx(1.0)  # best FDE from sample 0


def test_hand_computed_3_4_5() -> None:
    gt = np.zeros((1, 12, 2))
    pred = np.zeros((1, 1, 12, 2))
    pred[0, 0, :, 0] = 3.0
    pred[0, 0, :, 1] = 4.0
    ade, fde = min_ade_fde(pred, gt)
    assert ade[0] == pytest.approx(5.0) and fde[0] == pytest.approx(5.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_prediction_raises(bad: float) -> None:
    pred = np.zeros((6, 2, 12, 2))
    pred[4, 1, 3, 0] = bad
    with pytest.raises(MetricInputError, match="agent row 4"):
        min_ade_fde(pred, np.zeros((6, 12, 2)), chunk=4)


def test_shape_errors() -> None:
    with pytest.raises(MetricInputError, match="expected"):
        min_ade_fde(np.zeros((3, 2, 11, 2)), np.zeros((3, 12, 2)))
    with pytest.raises(MetricInputError, match="ground-truth future"):
        min_ade_fde(np.zeros((3, 2, 12, 2)), np.zeros((4, 12, 2)))


def test_summarize_pooled_and_slices() -> None:
    rng = np.random.default_rng(1)
    n = 400
    valid = rng.random((n, 8)) < 0.6
    is_ego = np.zeros(n, bool)
    is_ego[::7] = True
    valid[is_ego] = True
    frac = missing_fraction(valid)
    ade = rng.random(n) * 3
    fde = rng.random(n) * 5
    s = summarize(ade, fde, is_ego, frac)
    assert s["min_ade"] == pytest.approx(sum(ade) / n)
    assert s["min_fde"] == pytest.approx(sum(fde) / n)
    assert s["median_ade"] == pytest.approx(sorted(ade)[n // 2 - 1] / 2 + sorted(ade)[n // 2] / 2)
    ego = [i for i in range(n) if is_ego[i]]
    det = [i for i in range(n) if not is_ego[i]]
    assert s["ego_min_ade"] == pytest.approx(sum(ade[i] for i in ego) / len(ego))
    assert s["det_min_fde"] == pytest.approx(sum(fde[i] for i in det) / len(det))
    assert (s["num_agents"], s["num_ego"], s["num_dets"]) == (n, len(ego), len(det))
    # slice edges by the count of missing points out of 8: 0 | 1-2 | 3-4 | 5-8
    missing = [int(8 - sum(valid[i])) for i in range(n)]
    groups = {"0": [0], "(0, 0.25]": [1, 2], "(0.25, 0.5]": [3, 4], "(0.5, 1]": [5, 6, 7, 8]}
    assert list(s["slices"]) == list(groups)
    for label, counts in groups.items():
        members = [i for i in range(n) if missing[i] in counts]
        assert s["slices"][label]["count"] == len(members)
        assert s["slices"][label]["min_ade"] == pytest.approx(
            sum(ade[i] for i in members) / len(members)
        )
        assert s["slices"][label]["min_fde"] == pytest.approx(
            sum(fde[i] for i in members) / len(members)
        )


def test_summarize_slice_edges_exact() -> None:
    frac = np.array([0.0, 1e-9, 0.25, 0.25 + 1e-9, 0.5, 0.5 + 1e-9, 1.0])
    s = summarize(np.arange(7.0), np.arange(7.0), np.zeros(7, bool), frac)
    assert [v["count"] for v in s["slices"].values()] == [1, 2, 2, 2]
    assert s["slices"]["(0, 0.25]"]["min_ade"] == pytest.approx(1.5)
    assert s["ego_min_ade"] is None  # no ego: a mean over nothing is None


def test_history_error() -> None:
    gt = np.zeros((2, 8, 2))
    hist = np.zeros((2, 8, 2))
    hist[0, 2] = [3.0, 4.0]  # missing point, error 5
    hist[1, 0] = [0.0, 1.0]  # observed point, error 1
    valid = np.ones((2, 8), bool)
    valid[0, 2] = False
    valid[0, 5] = False  # missing point with error 0
    out = history_error(hist, gt, valid)
    assert out["all"] == pytest.approx(6.0 / 16)
    assert out["missing"] == pytest.approx(2.5)
    assert history_error(hist, gt, np.ones((2, 8), bool))["missing"] is None


def test_fold_average() -> None:
    per = {
        "eth": {"min_ade": 1.0, "num_agents": 10, "slices": {"0": {"count": 3, "min_ade": 2.0}}},
        "hotel": {"min_ade": 2.0, "num_agents": 5, "slices": {"0": {"count": 1, "min_ade": None}}},
    }
    avg = fold_average(per)
    assert avg["min_ade"] == pytest.approx(1.5)
    assert avg["num_agents"] == 15
    assert avg["slices"]["0"] == {"count": 4, "min_ade": None}
    assert fold_average({f: float(i) for i, f in enumerate("abcde")}) == pytest.approx(2.0)
    with pytest.raises(MetricInputError):
        fold_average({"a": {"x": 1.0}, "b": {"y": 1.0}})


def test_history_error_splits_missing_points_by_position() -> None:
    gt = np.zeros((3, 8, 2))
    hist = np.zeros((3, 8, 2))
    valid = np.ones((3, 8), bool)
    valid[0, :2] = False  # before the first detection: errors 1 and 3
    hist[0, 0], hist[0, 1] = [1.0, 0.0], [0.0, 3.0]
    valid[0, 4] = False  # in a gap: error 2
    hist[0, 4] = [2.0, 0.0]
    valid[1, 6:] = False  # after the last detection: errors 4 and 6
    hist[1, 6], hist[1, 7] = [4.0, 0.0], [0.0, 6.0]
    valid[2] = False  # no detection at all: counted after the last
    hist[2] = 10.0
    out = history_error(hist, gt, valid)
    assert out["before_first"] == pytest.approx(2.0)
    assert out["between"] == pytest.approx(2.0)
    assert out["after_last"] == pytest.approx((4 + 6 + 8 * np.sqrt(200)) / 10)
    assert history_error(hist, gt, np.ones((3, 8), bool))["between"] is None


def test_history_positions_and_their_summary() -> None:
    # bugs: a point between two observed ones classed as extrapolated (or the reverse); the
    # summary of per-point distances not the one history_error gives
    from t2fpv_bench.metrics import history_distances, history_positions, summarize_history

    valid = np.array([[0, 1, 0, 0, 1, 0, 1, 0], [0] * 8, [1] * 8], dtype=bool)
    assert history_positions(valid).tolist() == [[1, 0, 2, 2, 0, 2, 0, 3], [3] * 8, [0] * 8]
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(3, 8, 2))
    hist = gt + rng.normal(size=(3, 8, 2))
    dist = history_distances(hist, gt)
    assert dist[0, 2] == pytest.approx(np.linalg.norm(hist[0, 2] - gt[0, 2]))
    assert summarize_history(dist, history_positions(valid)) == history_error(hist, gt, valid)
