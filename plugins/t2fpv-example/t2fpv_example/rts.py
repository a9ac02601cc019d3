"""Kalman Rauch-Tung-Striebel smoothing of observed histories, as an imputer.

Each axis of each track is a constant-velocity state ``[position, velocity]`` driven by
continuous white-noise acceleration (spectral density ``accel_density``), observed with
Gaussian noise (``measurement_std``) at its valid steps only.  The prior on the first step is
centred on the first valid point, at rest, with standard deviations ``prior_pos_std`` and
``prior_vel_std``.

The RTS smoother's means are the posterior means of the states given all observations, i.e. the
solution of the model's normal equations.  This module solves those (an 16 x 16 block-
tridiagonal system per track, both axes at once) for every track in one batched
``numpy.linalg.solve``, which gives filterpy's ``KalmanFilter`` + ``rts_smoother`` result
without a Python loop over tracks or time steps (``tests/test_example_rts.py`` checks the two
agree).
"""

from __future__ import annotations

import numpy as np

from t2fpv_bench.api import Imputer
from t2fpv_bench.batch import SceneBatch
from t2fpv_example import __version__


def transition(dt: float) -> np.ndarray:
    """The constant-velocity transition matrix of one axis, [[1, dt], [0, 1]]."""
    return np.array([[1.0, dt], [0.0, 1.0]])


def process_noise(dt: float, accel_density: float) -> np.ndarray:
    """Continuous white-noise-acceleration process covariance of one axis over ``dt``."""
    return accel_density * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


def rts_smooth(
    obs: np.ndarray,
    valid: np.ndarray,
    dt: float = 0.4,
    accel_density: float = 0.5,
    measurement_std: float = 0.2,
    prior_pos_std: float = 10.0,
    prior_vel_std: float = 2.0,
) -> np.ndarray:
    """Return the RTS-smoothed positions [N, T, 2] of tracks ``obs`` [N, T, 2] (``valid`` [N, T]).

    Invalid steps of ``obs`` are ignored (they may hold NaN).  A track without any valid step
    comes back NaN.
    """
    obs = np.asarray(obs, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    n_tracks, steps = valid.shape
    f = transition(dt)
    qi = np.linalg.inv(process_noise(dt, accel_density))
    p0i = np.diag([1.0 / prior_pos_std**2, 1.0 / prior_vel_std**2])
    # information matrix of the dynamics + prior, the same for every track: [2T, 2T]
    first = np.zeros(steps)
    first[0] = 1.0
    not_first = 1.0 - first
    not_last = np.ones(steps)
    not_last[-1] = 0.0
    base = (
        np.kron(np.diag(first), p0i)
        + np.kron(np.diag(not_first), qi)
        + np.kron(np.diag(not_last), f.T @ qi @ f)
        - np.kron(np.eye(steps, k=-1), qi @ f)
        - np.kron(np.eye(steps, k=1), (qi @ f).T)
    )
    r_inv = 1.0 / measurement_std**2
    z = np.where(valid[..., None], obs, 0.0)
    info = np.broadcast_to(base, (n_tracks, 2 * steps, 2 * steps)).copy()
    pos = 2 * np.arange(steps)
    info[:, pos, pos] += r_inv * valid
    rhs = np.zeros((n_tracks, 2 * steps, 2))
    rhs[:, pos, :] = r_inv * z
    count = valid.sum(axis=1)
    first_valid = np.argmax(valid, axis=1)
    prior_mean = obs[np.arange(n_tracks), first_valid]  # [N, 2]; velocity prior mean is 0
    rhs[:, 0, :] += p0i[0, 0] * np.where(count[:, None] > 0, prior_mean, 0.0)
    states = np.linalg.solve(info, rhs)  # [N, 2T, 2]: rows alternate position, velocity
    out = states[:, pos, :]
    out[count == 0] = np.nan
    return out


class KalmanRTSImputer(Imputer):
    """Fills missing points with a constant-velocity Kalman RTS smoother.

    With ``keeps_observed=True`` (default) valid points are returned as observed and only the
    missing ones take the smoothed value; with False every point is the smoothed one (which
    also smooths detection noise on valid points).  The plugin declares exactly that.
    """

    name = "rts"
    version = __version__
    api_version = 1  # the plugin API this class is written against

    def __init__(
        self,
        dt: float = 0.4,
        accel_density: float = 0.5,
        measurement_std: float = 0.2,
        prior_pos_std: float = 10.0,
        prior_vel_std: float = 2.0,
        keeps_observed: bool = True,
    ) -> None:
        for label, value in (("dt", dt), ("accel_density", accel_density),
                             ("measurement_std", measurement_std),
                             ("prior_pos_std", prior_pos_std), ("prior_vel_std", prior_vel_std)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be a finite number > 0, got {value}")
        self.dt = float(dt)
        self.accel_density = float(accel_density)
        self.measurement_std = float(measurement_std)
        self.prior_pos_std = float(prior_pos_std)
        self.prior_vel_std = float(prior_vel_std)
        self.keeps_observed = bool(keeps_observed)

    def impute(self, batch: SceneBatch) -> np.ndarray:
        """Return the history [A, 8, 2] float32 with every missing point filled."""
        obs = np.asarray(batch.obs)
        valid = np.asarray(batch.valid, dtype=bool)
        smoothed = rts_smooth(obs, valid, self.dt, self.accel_density, self.measurement_std,
                              self.prior_pos_std, self.prior_vel_std)
        if self.keeps_observed:
            smoothed = np.where(valid[..., None], obs, smoothed)
        return smoothed.astype(np.float32)
