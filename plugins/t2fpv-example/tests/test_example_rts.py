"""KalmanRTSImputer: agrees with filterpy's Kalman filter + RTS smoother, fills exactly."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from t2fpv_example.rts import KalmanRTSImputer, process_noise, rts_smooth, transition

from t2fpv_bench.testing import make_batch

PARAMS = dict(dt=0.4, accel_density=0.7, measurement_std=0.25, prior_pos_std=8.0,
              prior_vel_std=1.5)


def filterpy_smooth(obs: np.ndarray, valid: np.ndarray, dt, accel_density, measurement_std,
                    prior_pos_std, prior_vel_std) -> np.ndarray:
    """One track through filterpy (state [x, vx, y, vy]); the prior is on the first step."""
    kf = KalmanFilter(dim_x=4, dim_z=2)
    f, q = transition(dt), process_noise(dt, accel_density)
    kf.F = np.kron(np.eye(2), f)
    kf.Q = np.kron(np.eye(2), q)
    kf.H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    kf.R = np.eye(2) * measurement_std**2
    first = obs[np.argmax(valid)]
    kf.x = np.array([first[0], 0.0, first[1], 0.0])
    kf.P = np.diag([prior_pos_std**2, prior_vel_std**2] * 2)
    means, covs = [], []
    for t in range(obs.shape[0]):
        if t > 0:
            kf.predict()
        kf.update(obs[t] if valid[t] else None)
        means.append(kf.x.copy())
        covs.append(kf.P.copy())
    smoothed, _, _, _ = kf.rts_smoother(np.array(means), np.array(covs))
    return smoothed[:, [0, 2]]


def test_vectorised_smoother_matches_filterpy() -> None:
    batch = make_batch(12, (1, 6), 0.45, seed=4)
    obs, valid = np.asarray(batch.obs, np.float64), batch.valid
    ours = rts_smooth(obs, valid, **PARAMS)
    ref = np.stack([filterpy_smooth(obs[i], valid[i], **PARAMS) for i in range(len(obs))])
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)
    assert np.isfinite(ours).all()


def test_keeps_observed_by_default_and_smooths_all_when_told() -> None:
    batch = make_batch(6, (2, 5), 0.4, seed=2)
    kept = KalmanRTSImputer().impute(batch)
    assert kept.dtype == np.float32 and kept.shape == batch.obs.shape
    np.testing.assert_array_equal(kept[batch.valid], batch.obs[batch.valid])
    smoothed = KalmanRTSImputer(keeps_observed=False).impute(batch)
    assert KalmanRTSImputer(keeps_observed=False).keeps_observed is False
    assert not np.allclose(smoothed[batch.valid], batch.obs[batch.valid])
    np.testing.assert_allclose(smoothed[~batch.valid], kept[~batch.valid], atol=1e-6)


def test_constant_velocity_track_is_filled_exactly() -> None:
    # a noise-free straight walk: with tiny measurement noise the smoother recovers the gaps
    t = np.arange(8, dtype=np.float64)
    track = np.stack([3.0 + 0.5 * t, 7.0 - 0.3 * t], axis=-1)[None]
    valid = np.array([[False, True, False, True, True, False, False, True]])
    obs = np.where(valid[..., None], track, np.nan)
    out = rts_smooth(obs, valid, measurement_std=1e-4, accel_density=1e-2, prior_pos_std=100.0,
                     prior_vel_std=100.0)
    np.testing.assert_allclose(out, track, atol=1e-4)


def test_track_without_valid_points_is_nan_and_bad_config_rejected() -> None:
    obs = np.full((1, 8, 2), np.nan)
    assert np.isnan(rts_smooth(obs, np.zeros((1, 8), bool))).all()
    with pytest.raises(ValueError, match="measurement_std"):
        KalmanRTSImputer(measurement_std=0.0)
