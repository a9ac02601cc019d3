"""Table II metrics (AP_2D / AP_BEV, AMOTA / AMOTP) on hand-made cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from t2fpv_bench.card.table2 import (
    COUNT_FIELDS,
    RECALL_TARGETS,
    TRACK_SCORE_GRID,
    amota_amotp,
    average_precision,
    box_iou,
    match_image,
)


def test_box_iou_known_values() -> None:
    a = np.array([[0, 0, 2, 2]])
    b = np.array([[1, 0, 3, 2], [0, 0, 2, 2], [5, 5, 6, 6]])
    np.testing.assert_allclose(box_iou(a, b), [[2 / 6, 1.0, 0.0]])


def test_greedy_matching_by_score_duplicates_and_ignore_regions() -> None:
    gt = np.array([[0, 0, 10, 20], [50, 0, 60, 20]])
    ignore = np.array([False, True])
    det = np.array([[0, 0, 10, 19], [1, 0, 10, 20], [50, 0, 60, 20], [100, 0, 110, 20]])
    score = np.array([0.6, 0.9, 0.8, 0.7])
    m = match_image(det, score, gt, ignore)
    # the higher-scored of the two boxes on GT 0 is the TP, the other a duplicate FP;
    # the box on the ignore region is neither; the box on nothing is an FP
    np.testing.assert_array_equal(m, [0, 1, -1, 0])


def test_average_precision_known_values() -> None:
    assert average_precision(np.array([0.9, 0.8]), np.array([1, 1]), 2) == pytest.approx(1.0)
    # half of the GT found, no false positive: precision 1 up to recall 0.5 (51 of 101 points)
    assert average_precision(np.array([0.9]), np.array([1]), 2) == pytest.approx(51 / 101)
    # a false positive above the only TP: precision 1/2 at recall 1
    assert average_precision(np.array([0.9, 0.5]), np.array([0, 1]), 1) == pytest.approx(0.5)
    # the same FP below the TP costs nothing
    assert average_precision(np.array([0.5, 0.9]), np.array([0, 1]), 1) == pytest.approx(1.0)
    assert np.isnan(average_precision(np.zeros(0), np.zeros(0), 0))


def _counts(objects, matches, switches, fps, dist_per_match):
    row = dict.fromkeys(COUNT_FIELDS, 0.0)
    row.update(num_objects=objects, num_matches=matches, num_switches=switches,
               num_false_positives=fps, num_misses=objects - matches - switches,
               dist_sum=dist_per_match * (matches + switches))
    return [row[k] for k in COUNT_FIELDS]


def test_amota_amotp_perfect_and_half_recall() -> None:
    n = len(TRACK_SCORE_GRID)
    perfect = np.array([_counts(100, 100, 0, 0, 0.3)] * n)
    amota, amotp = amota_amotp(perfect)
    assert amota == pytest.approx(1.0) and amotp == pytest.approx(0.3)
    # recall 0.5 at every threshold, no FP or switch: MOTAR 1 for targets <= 0.5, else 0 and
    # MOTP the 2 m gate
    half = np.array([_counts(100, 50, 0, 0, 0.4)] * n)
    amota, amotp = amota_amotp(half)
    reached = (RECALL_TARGETS <= 0.5 + 1e-12).sum()
    assert amota == pytest.approx(reached / len(RECALL_TARGETS))
    assert amotp == pytest.approx((0.4 * reached + 2.0 * (40 - reached)) / 40)
    # false positives lower MOTAR; a stricter threshold with fewer FPs is chosen when it still
    # reaches the recall target
    noisy = np.array([_counts(100, 100, 0, 50, 0.3)] + [_counts(100, 100, 0, 0, 0.3)] * (n - 1))
    assert amota_amotp(noisy)[0] == pytest.approx(1.0)
    only_noisy = np.array([_counts(100, 100, 0, 50, 0.3)] * n)
    assert amota_amotp(only_noisy)[0] < 0.7


def test_iou_of_exactly_one_half_is_a_true_positive_and_just_below_is_not() -> None:
    gt = np.array([[0.0, 0.0, 10.0, 20.0]])  # area 200
    half = np.array([[0.0, 0.0, 10.0, 10.0]])  # inside it, area 100: IoU exactly 0.5
    below = np.array([[0.0, 0.0, 10.0, 9.9]])  # IoU 0.495
    assert box_iou(half, gt)[0, 0] == 0.5
    one = np.array([1.0])
    np.testing.assert_array_equal(match_image(half, one, gt, np.array([False])), [1])
    np.testing.assert_array_equal(match_image(below, one, gt, np.array([False])), [0])
    # the same boundary decides whether a box on an ignore region is ignored
    np.testing.assert_array_equal(match_image(half, one, gt, np.array([True])), [-1])
    np.testing.assert_array_equal(match_image(below, one, gt, np.array([True])), [0])
    # AP of the split: the half-overlapping box finds the GT (AP 1), the other does not (AP 0)
    assert average_precision(one, match_image(half, one, gt, np.array([False])), 1) == 1.0
    assert average_precision(one, match_image(below, one, gt, np.array([False])), 1) == 0.0
