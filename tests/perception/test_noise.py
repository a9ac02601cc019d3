"""The tracker's Kalman noise: estimators on synthetic data, the model it gives, the params."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from t2fpv_bench.perception import KalmanNoise, PerceptionParams
from t2fpv_bench.perception.noise import accel_moments, error_moments, estimate_noise
from t2fpv_bench.perception.tracker import kalman_model, track_windows


def test_measurement_covariance_is_recovered_from_errors() -> None:
    rng = np.random.default_rng(0)
    cov = np.array([[0.5, 0.12], [0.12, 0.2]])
    gt = rng.uniform(-10, 10, (40000, 2))
    det = gt + rng.multivariate_normal([0.3, -0.1], cov, size=len(gt))
    det[::97] = np.nan  # rows with a NaN are skipped
    half = len(gt) // 2
    moments = error_moments(det[:half], gt[:half]) + error_moments(det[half:], gt[half:])
    noise = estimate_noise(moments, np.array([10.0, 10.0]))
    np.testing.assert_allclose(noise.measurement_cov, cov, atol=0.01)  # mean removed
    assert moments[0] == len(gt) - len(range(0, len(gt), 97))


def test_accel_variance_is_recovered_from_white_noise_acceleration_walkers() -> None:
    rng = np.random.default_rng(1)
    dt, var = 0.4, 0.3
    steps, peds = 400, 30
    a = rng.normal(0.0, np.sqrt(var), (steps, peds, 2))  # piecewise-constant acceleration
    v = np.cumsum(a * dt, axis=0) - a * dt + 1.0
    x = np.cumsum(v * dt + a * dt**2 / 2, axis=0)
    present = np.ones((steps, peds), bool)
    present[100:110, 3] = False  # a gap: triples across it are not used
    x[~present] = np.nan
    m = accel_moments(x, present, dt)
    noise = estimate_noise(np.array([3.0, 0, 0, 1.0, 0, 1.0]), m)
    assert noise.accel_var == pytest.approx(var, rel=0.05)
    assert np.isfinite(m).all()
    assert m[0] == 2 * ((steps - 2) * peds - 12)


def test_too_few_samples_and_bad_noise_are_refused() -> None:
    with pytest.raises(ValueError, match="too few samples"):
        estimate_noise(np.array([2.0, 0, 0, 1, 0, 1]), np.array([5.0, 1.0]))
    with pytest.raises(ValueError, match="positive definite"):
        KalmanNoise(((1.0, 2.0), (2.0, 1.0)), 0.5)
    with pytest.raises(ValueError, match="accel_var"):
        KalmanNoise(((1.0, 0.0), (0.0, 1.0)), 0.0)
    with pytest.raises(ValueError, match="kalman_noise"):
        PerceptionParams(kalman_noise="learned")


def test_model_uses_the_given_noise_and_params_noise_by_default() -> None:
    params = PerceptionParams()
    fixed = kalman_model(0.4, params)
    s2 = params.measurement_sigma**2
    np.testing.assert_array_equal(fixed.R, np.eye(2) * s2)
    np.testing.assert_array_equal(
        fixed.P0, np.diag([s2, params.init_velocity_sigma**2] * 2))
    same = kalman_model(0.4, params, KalmanNoise.from_params(params))
    np.testing.assert_array_equal(same.Q, fixed.Q)
    est = KalmanNoise(((0.6, 0.1), (0.1, 0.3)), 0.2)
    model = kalman_model(0.4, params, est)
    np.testing.assert_array_equal(model.R, [[0.6, 0.1], [0.1, 0.3]])
    np.testing.assert_array_equal(model.P0[np.ix_([0, 2], [0, 2])], model.R)
    np.testing.assert_allclose(model.Q, fixed.Q * 0.2 / params.process_noise)


def test_noise_changes_the_tracks() -> None:
    # one walker with noisy detections: a larger measurement noise smooths more
    rng = np.random.default_rng(3)
    steps = np.arange(8)
    xy = np.stack([0.5 * steps, np.zeros(8)], axis=1) + rng.normal(0, 0.15, (8, 2))
    params = dataclasses.replace(PerceptionParams(), track_box_size=3.0)
    trk_fixed = track_windows(np.zeros(8, int), steps, xy, np.zeros(8), 1, 0.4, params)
    trk_smooth = track_windows(np.zeros(8, int), steps, xy, np.zeros(8), 1, 0.4, params,
                               noise=KalmanNoise(((4.0, 0.0), (0.0, 4.0)), 0.01))
    assert len(trk_fixed.window) == len(trk_smooth.window) == 1
    truth = np.stack([0.5 * steps, np.zeros(8)], axis=1)
    err_fixed = np.abs(trk_fixed.xy[0, 3:, 1] - truth[3:, 1]).mean()
    err_smooth = np.abs(trk_smooth.xy[0, 3:, 1] - truth[3:, 1]).mean()
    assert err_smooth < err_fixed


def test_tracks_name_the_detection_of_each_point_and_assembly_counts_own_points() -> None:
    from types import SimpleNamespace

    from t2fpv_bench.dataset.assemble import _own_points

    steps = np.arange(8)
    xy = np.stack([0.5 * steps, np.zeros(8)], axis=1)
    keep = steps != 4  # a missed frame
    trk = track_windows(np.zeros(7, int), steps[keep], xy[keep], np.zeros(7), 1, 0.4,
                        PerceptionParams())
    assert len(trk.window) == 1
    np.testing.assert_array_equal(trk.det_index[0], [0, 1, 2, 3, -1, 4, 5, 6])
    det_ped = np.array([2, 2, 2, 5, 5, 5, 5])  # the last four detections are someone else's
    perc = SimpleNamespace(trk_det=trk.det_index, det_ped=det_ped, trk_xy=trk.xy)
    np.testing.assert_array_equal(_own_points(perc, np.array([0]), np.array([2])), [3])
    np.testing.assert_array_equal(_own_points(perc, np.array([0]), np.array([5])), [4])
