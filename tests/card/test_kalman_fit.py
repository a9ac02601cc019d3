"""The Kalman noise fit's GT motion term on hand-made files: each file with its own step."""

from __future__ import annotations

import numpy as np
import pytest

from t2fpv_bench.card.kalman_fit import split_accel_moments
from t2fpv_bench.perception.params import ETH_STEP_SECONDS, STEP_SECONDS
from t2fpv_bench.raw import RawTrajectories


def _file(name: str, x: list[float]) -> RawTrajectories:
    """One pedestrian moving along x through ``x`` (one point per frame), y fixed."""
    xy = np.stack([np.asarray(x, float), np.zeros(len(x))], 1)[:, None, :]
    return RawTrajectories(name, "ab" * 32, np.arange(len(x)) * 10, np.array([1]), xy)


def test_every_file_is_differenced_with_its_own_step_time() -> None:
    # x = 0, 0, 1: one triple, second difference 1 along x and 0 along y (2 samples per file)
    eth = _file("eth/train/biwi_eth_train.txt", [0.0, 0.0, 1.0])
    zara = _file("eth/train/crowds_zara01_train.txt", [0.0, 0.0, 1.0])
    assert ETH_STEP_SECONDS == pytest.approx(2 / 3) and STEP_SECONDS == 0.4
    np.testing.assert_allclose(split_accel_moments([zara]), [2, 2 / 0.4**4])
    np.testing.assert_allclose(split_accel_moments([eth]), [2, 2 / (2 / 3) ** 4])
    both = split_accel_moments([eth, zara])
    np.testing.assert_allclose(both, [4, 2 / (2 / 3) ** 4 + 2 / 0.4**4])
    # the eth step is 5/3 of the others: the same motion is (5/3)^4 = 7.7 times calmer
    assert both[1] / 4 == pytest.approx((1 / 0.4**4) * (1 + 0.6**4) / 2)
