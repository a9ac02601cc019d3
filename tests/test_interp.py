"""fill_linear equals the reference's pandas slinear interpolation with extrapolation."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from t2fpv_bench.interp import fill_linear


def _pandas_reference(xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    frame = pd.DataFrame(np.where(valid[:, None], xy, np.nan))
    return frame.interpolate(
        method="slinear", fill_value="extrapolate", limit_direction="both"
    ).to_numpy()


def test_matches_pandas_on_random_masks() -> None:
    rng = np.random.default_rng(0)
    valid = rng.random((400, 8)) < 0.55
    valid[valid.sum(axis=1) < 2, :2] = True  # pandas needs two points to extrapolate
    xy = rng.normal(size=(400, 8, 2)) * 3
    out = fill_linear(xy, valid)
    for i in range(len(xy)):
        np.testing.assert_allclose(out[i], _pandas_reference(xy[i], valid[i]), atol=1e-12)


def test_known_values_and_edge_cases() -> None:
    xy = np.zeros((3, 8, 2))
    xy[0, :, 0] = np.arange(8) * 2.0
    valid = np.zeros((3, 8), bool)
    valid[0, [2, 4]] = True  # line through (2, 4) and (4, 8): x = 2 t
    valid[1, 5] = True  # a single point is held constant
    xy[1, 5] = [3.0, -1.0]
    out = fill_linear(xy, valid)
    np.testing.assert_allclose(out[0, :, 0], np.arange(8) * 2.0)
    np.testing.assert_allclose(out[1], np.tile([3.0, -1.0], (8, 1)))
    assert np.isnan(out[2]).all()  # nothing valid: nothing to fill from


@pytest.mark.parametrize("t", [3, 8, 20])
def test_valid_points_unchanged(t: int) -> None:
    rng = np.random.default_rng(t)
    xy = rng.normal(size=(50, t, 2))
    valid = rng.random((50, t)) < 0.5
    out = fill_linear(xy, valid)
    np.testing.assert_array_equal(out[valid], xy[valid])
