"""Tracker scoring (py-motmetrics CLEAR-MOT / IDF1) on a hand-made window."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from t2fpv_bench.card.table2 import COUNT_FIELDS
from t2fpv_bench.card.tracking_eval import summarize_counts, window_counts
from t2fpv_bench.raw import RawTrajectories


def test_switch_false_positive_and_miss():
    t = np.arange(20, dtype=float)
    xy = np.full((20, 3, 2), np.nan)
    xy[:, 0] = np.stack([t, np.full(20, -5.0)], 1)  # ego
    xy[:, 1] = np.stack([t, np.zeros(20)], 1)  # the one visible GT
    xy[:, 2] = np.stack([t, np.full(20, 9.0)], 1)  # never visible enough
    traj = RawTrajectories("a/b.txt", "0" * 64, np.arange(20) * 10, np.array([1, 2, 3]), xy)
    gt = xy[:8, 1]
    trk_a = np.full((8, 2), np.nan)
    trk_a[:4] = gt[:4] + [0.0, 0.1]  # id 7 follows the GT for 4 frames
    trk_b = np.full((8, 2), np.nan)
    trk_b[4:7] = gt[4:7] + [0.0, 0.3]  # then id 8 for 3 frames; frame 7 is a miss
    trk_c = np.full((8, 2), np.nan)
    trk_c[2] = [50.0, 50.0]  # a false positive
    perc = SimpleNamespace(
        vis_window=np.array([0, 0, 0]), vis_ped=np.array([0, 1, 2]),
        vis_pixels=np.array([[900] * 8, [150] * 8, [99] * 8], np.int32),
        trk_window=np.array([0, 0, 0]), trk_id=np.array([7, 8, 9]),
        trk_xy=np.stack([trk_a, trk_b, trk_c]),
    )
    counts = window_counts(traj, np.array([[0, 0]]), perc, np.array([0]))
    c = dict(zip(COUNT_FIELDS, counts[0], strict=True))
    assert c["num_objects"] == 8
    assert c["num_switches"] == 1 and c["num_false_positives"] == 1 and c["num_misses"] == 1
    assert c["num_matches"] == 6  # 7 matched frames, one of them the switch
    s = summarize_counts(counts)
    assert s["mota"] == pytest.approx(1 - 3 / 8)
    assert s["motp"] == pytest.approx((4 * 0.1 + 3 * 0.3) / 7)
    # IDF1: GT <-> id 7 (4 frames): IDTP 4, IDFN 4, IDFP 3 + 1
    assert s["idf1"] == pytest.approx(2 * 4 / (2 * 4 + 4 + 4))
    assert s["id_switches"] == 1
    # counts add up over windows
    assert summarize_counts(np.vstack([counts, counts]))["mota"] == pytest.approx(s["mota"])


def test_group_counts_equal_sum_of_window_counts():
    t = np.arange(20, dtype=float)
    xy = np.full((20, 2, 2), np.nan)
    xy[:, 0] = np.stack([t, np.full(20, -5.0)], 1)
    xy[:, 1] = np.stack([t, np.zeros(20)], 1)
    traj = RawTrajectories("a/b.txt", "0" * 64, np.arange(20) * 10, np.array([1, 2]), xy)
    # window 0 tracks the GT with id 7 throughout; window 1 with id 8 then id 7 (one switch).
    # Scored as one sequence without per-window ids, window 1 would start with a switch too.
    w0 = xy[:8, 1] + [0.0, 0.2]
    w1a = np.full((8, 2), np.nan)
    w1a[:4] = xy[1:5, 1]
    w1b = np.full((8, 2), np.nan)
    w1b[4:] = xy[5:9, 1]
    perc = SimpleNamespace(
        vis_window=np.array([0, 1]), vis_ped=np.array([1, 1]),
        vis_pixels=np.full((2, 8), 500, np.int32),
        trk_window=np.array([0, 1, 1]), trk_id=np.array([7, 8, 7]),
        trk_xy=np.stack([w0, w1a, w1b]),
    )
    windows = np.array([[0, 0], [0, 1]])
    from t2fpv_bench.card.tracking_eval import group_counts

    single = window_counts(traj, windows, perc, np.array([0, 1]))
    grouped = group_counts(traj, windows, perc, [np.array([0, 1])])
    np.testing.assert_allclose(grouped[0], single.sum(axis=0))
    c = dict(zip(COUNT_FIELDS, grouped[0], strict=True))
    assert c["num_switches"] == 1 and c["num_objects"] == 16


def test_amota_counts_match_within_the_2_m_gate_per_score_threshold() -> None:
    from t2fpv_bench.card.table2 import TRACK_SCORE_GRID
    from t2fpv_bench.card.tracking_eval import amota_group_counts

    t = np.arange(20, dtype=float)
    xy = np.full((20, 3, 2), np.nan)
    xy[:, 0] = np.stack([t, np.full(20, -5.0)], 1)  # ego
    xy[:, 1] = np.stack([t, np.zeros(20)], 1)  # GT 1
    xy[:, 2] = np.stack([t, np.full(20, 10.0)], 1)  # GT 2
    traj = RawTrajectories("a/b.txt", "0" * 64, np.arange(20) * 10, np.array([1, 2, 3]), xy)
    perc = SimpleNamespace(
        vis_window=np.array([0, 0, 0]), vis_ped=np.array([0, 1, 2]),
        vis_pixels=np.full((3, 8), 500, np.int32),  # the ego too: it must not count
        trk_window=np.array([0, 0]), trk_id=np.array([7, 8]),
        # track 7 1.5 m beside GT 1 (inside 2 m, outside 1 m), score 0.5;
        # track 8 2.5 m beside GT 2 (outside 2 m), score 0.9
        trk_xy=np.stack([xy[:8, 1] + [0.0, 1.5], xy[:8, 2] + [0.0, 2.5]]),
        trk_score=np.array([0.5, 0.9]),
    )
    counts = amota_group_counts(traj, np.array([[0, 0]]), perc, [np.array([0])])
    assert counts.shape == (1, len(TRACK_SCORE_GRID), len(COUNT_FIELDS))
    expected = []
    for thr in TRACK_SCORE_GRID:
        with7, with8 = thr <= 0.5, thr <= 0.9
        matches = 8 if with7 else 0
        expected.append({"num_objects": 16, "num_matches": matches, "num_switches": 0,
                         "num_false_positives": 8 * with8, "num_misses": 16 - matches,
                         "dist_sum": 1.5 * matches, "idtp": 0, "idfp": 0, "idfn": 0})
    np.testing.assert_allclose(counts[0], [[e[k] for k in COUNT_FIELDS] for e in expected])
