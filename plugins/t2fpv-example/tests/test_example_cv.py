"""ConstantVelocityPredictor: exact constant-velocity extrapolation, seeded angular noise."""

from __future__ import annotations

import numpy as np
import pytest
from t2fpv_example.cv import ConstantVelocityPredictor

from t2fpv_bench.testing import filled_history, make_batch


def test_sample_zero_continues_the_last_velocity_exactly() -> None:
    batch = make_batch(3, 3, 0.3, seed=1)
    hist = filled_history(batch).astype(np.float64)
    pred = ConstantVelocityPredictor().predict(batch, hist, k=5, seed=0)
    assert pred.shape == (batch.num_agents, 5, 12, 2) and pred.dtype == np.float32
    v = hist[:, -1] - hist[:, -2]
    expected = hist[:, -1, None] + np.arange(1, 13)[None, :, None] * v[:, None]
    np.testing.assert_allclose(pred[:, 0], expected, atol=1e-4)


def test_samples_rotate_the_velocity_with_the_configured_spread() -> None:
    batch = make_batch(40, 5, 0.2, seed=2)
    hist = filled_history(batch).astype(np.float64)
    model = ConstantVelocityPredictor(angle_std_deg=20.0)
    pred = model.predict(batch, hist, k=50, seed=7).astype(np.float64)
    step = pred[:, :, 0] - hist[:, -1, None]  # first predicted displacement, [A, K, 2]
    v = hist[:, -1] - hist[:, -2]
    moving = np.linalg.norm(v, axis=-1) > 0.2
    # rotation keeps the speed, every step has the same displacement
    np.testing.assert_allclose(np.linalg.norm(step, axis=-1)[moving],
                               np.repeat(np.linalg.norm(v, axis=-1)[moving, None], 50, 1),
                               rtol=1e-4)
    np.testing.assert_allclose(pred[:, :, -1] - hist[:, -1, None], 12 * step, atol=1e-3)
    angle = np.arctan2(step[..., 1], step[..., 0]) - np.arctan2(v[:, 1], v[:, 0])[:, None]
    angle = (angle + np.pi) % (2 * np.pi) - np.pi
    noisy = np.degrees(angle[moving][:, 1:])
    assert abs(noisy.mean()) < 1.0 and 19.0 < noisy.std() < 21.0
    np.testing.assert_allclose(angle[moving][:, 0], 0.0, atol=1e-4)


def test_seeded_and_velocity_window() -> None:
    batch = make_batch(3, 3, 0.3, seed=3)
    hist = filled_history(batch)
    model = ConstantVelocityPredictor()
    first = model.predict(batch, hist, 8, 1)
    np.testing.assert_array_equal(first, model.predict(batch, hist, 8, 1))
    assert not np.array_equal(model.predict(batch, hist, 8, 1), model.predict(batch, hist, 8, 2))
    avg = ConstantVelocityPredictor(velocity_steps=7, angle_std_deg=0.0)
    pred = avg.predict(batch, hist, 2, 0).astype(np.float64)
    v = (hist[:, -1] - hist[:, 0]).astype(np.float64) / 7
    np.testing.assert_allclose(pred[:, 1, 0], hist[:, -1] + v, atol=1e-4)
    with pytest.raises(ValueError):
        ConstantVelocityPredictor(velocity_steps=8)
