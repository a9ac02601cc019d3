"""Kalman noise of the tracker estimated from data: detections against the ground truth.

The paper's tracker uses state and observation noise covariances computed from the data
(docs/reference.md, "Detection and tracking quality").  Here, per fold, from its train split only:

* measurement noise ``R``: the covariance of the ground-plane position error of the detector's
  true detections (false positives excluded) against the GT position of the pedestrian
  detected;
* process noise: the variance of the white-noise acceleration of the constant-velocity model
  (filterpy ``Q_discrete_white_noise``), from the second differences of the GT trajectories.
  Under that model the second difference of positions over steps of ``dt`` seconds has
  variance ``accel_var * dt**4 / 2`` per axis, so ``accel_var = 2 E[(d2 x)^2] / dt**4``
  (averaged over both axes; each file with its own step time).

Both are gathered as additive moment vectors, so the moments of any set of images or files add
up before :func:`estimate_noise` turns them into a :class:`KalmanNoise`.
"""

from __future__ import annotations

import numpy as np

from t2fpv_bench.perception.tracker import KalmanNoise

#: Entries of a detection error moment vector: count, sums of ex, ey, ex^2, ex*ey, ey^2.
ERROR_MOMENTS = 6
#: Entries of an acceleration moment vector: count (per axis), sum of (2 d2x^2 / dt^4) over
#: both axes.
ACCEL_MOMENTS = 2


def error_moments(det_xy: np.ndarray, gt_xy: np.ndarray) -> np.ndarray:
    """Return float64 [6] moments of the position errors ``det_xy - gt_xy`` ([N, 2] each);
    rows with a NaN are skipped."""
    e = np.asarray(det_xy, dtype=np.float64).reshape(-1, 2) - \
        np.asarray(gt_xy, dtype=np.float64).reshape(-1, 2)
    e = e[np.isfinite(e).all(axis=1)]
    ex, ey = e[:, 0], e[:, 1]
    return np.array([len(e), ex.sum(), ey.sum(), (ex * ex).sum(), (ex * ey).sum(),
                     (ey * ey).sum()])


def accel_moments(xy: np.ndarray, present: np.ndarray, dt: float) -> np.ndarray:
    """Return float64 [2] acceleration moments of GT trajectories ``xy`` [T, P, 2] (NaN where
    absent; ``present`` bool [T, P]) sampled every ``dt`` seconds: the number of per-axis
    samples and the sum of ``2 (d2 x)^2 / dt^4`` over them, over every triple of consecutive
    frames in which a pedestrian is present."""
    xy = np.asarray(xy, dtype=np.float64)
    present = np.asarray(present, dtype=bool)
    if len(xy) < 3:
        return np.zeros(ACCEL_MOMENTS)
    ok = present[:-2] & present[1:-1] & present[2:]
    d2 = xy[2:] - 2.0 * xy[1:-1] + xy[:-2]  # [T-2, P, 2]
    d2 = d2[ok]
    return np.array([d2.size, float((2.0 * d2 * d2 / dt**4).sum())])


def estimate_noise(errors: np.ndarray, accel: np.ndarray) -> KalmanNoise:
    """Return the :class:`KalmanNoise` of summed moment vectors ``errors`` [6] and ``accel``
    [2] (from :func:`error_moments` and :func:`accel_moments`).

    ``R`` is the (mean-removed, ``n - 1``) covariance of the errors.  Raises ``ValueError``
    with fewer than 3 errors or no acceleration sample.
    """
    errors = np.asarray(errors, dtype=np.float64)
    accel = np.asarray(accel, dtype=np.float64)
    n = errors[0]
    if n < 3 or accel[0] < 1:
        raise ValueError(f"too few samples to estimate the Kalman noise: {int(n)} detection "
                         f"errors and {int(accel[0])} acceleration samples (expected >= 3 and "
                         ">= 1)")
    mx, my = errors[1] / n, errors[2] / n
    cxx = (errors[3] - n * mx * mx) / (n - 1)
    cxy = (errors[4] - n * mx * my) / (n - 1)
    cyy = (errors[5] - n * my * my) / (n - 1)
    return KalmanNoise(((cxx, cxy), (cxy, cyy)), accel[1] / accel[0])
