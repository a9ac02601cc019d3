"""Per-window multi-object tracker: constant-velocity Kalman filter + BEV IoU + Hungarian.

Runs independently on every window (the 8 observed frames of one ego's view), all windows at
once: the Kalman predict/update of every live track of every window is one batched numpy step
(``einsum``), the model matrices come from filterpy (``Q_discrete_white_noise``), and the
association is the Hungarian assignment (``scipy.optimize.linear_sum_assignment``) maximising
the BEV IoU of axis-aligned footprint boxes (side ``track_box_size``) between each track's
predicted position and the detections; pairs below ``iou_threshold`` are never matched.  Where
the candidate pairs of a window form no conflict (every track and detection has at most one
candidate) the assignment is read off directly, which is what the Hungarian method returns.

Life cycle (after SORT / AB3DMOT, score-aware): an unmatched detection with a score of at least
``birth_score`` starts a track at its position with zero velocity (lower-score detections only
extend existing tracks); a track unmatched for more than ``max_age`` consecutive steps is
deleted; a track is kept in the output when it was matched at least ``min_hits`` times.  A
track's output point at a step is its posterior state where it was matched to a detection at
that step, NaN elsewhere; its heading there is the matched detection's heading.  A track's
confidence (``score``, for AMOTA) is the mean score of the detections it was matched to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from scipy.optimize import linear_sum_assignment

from t2fpv_bench.perception.params import PerceptionParams


@dataclass(frozen=True, eq=False)
class KalmanModel:
    """Constant-velocity model on the ground plane, state ``[x, vx, y, vy]``."""

    F: np.ndarray  # [4, 4] state transition
    H: np.ndarray  # [2, 4] measurement (positions)
    Q: np.ndarray  # [4, 4] process noise
    R: np.ndarray  # [2, 2] measurement noise
    P0: np.ndarray  # [4, 4] covariance of a new track


@dataclass(frozen=True)
class KalmanNoise:
    """The tracker's noise model: measurement covariance and white-noise acceleration variance.

    ``measurement_cov`` is the 2x2 ground-plane covariance (m^2) of a detection's position
    error, ``accel_var`` the variance (m^2/s^4) of the piecewise-constant white-noise
    acceleration of the constant-velocity model (filterpy ``Q_discrete_white_noise``).  Built
    from :class:`PerceptionParams` (:meth:`from_params`) or estimated from detections against
    the ground truth (:func:`t2fpv_bench.perception.noise.estimate_noise`).
    """

    measurement_cov: tuple[tuple[float, float], tuple[float, float]]
    accel_var: float

    def __post_init__(self) -> None:
        cov = np.asarray(self.measurement_cov, dtype=np.float64)
        if cov.shape != (2, 2) or not np.isfinite(cov).all() or cov[0, 0] <= 0 \
                or np.linalg.det(cov) <= 0 or not np.allclose(cov, cov.T):
            raise ValueError("KalmanNoise.measurement_cov must be a symmetric positive definite "
                             f"2x2 matrix, got {self.measurement_cov!r}")
        if not (np.isfinite(self.accel_var) and self.accel_var > 0):
            raise ValueError(f"KalmanNoise.accel_var must be > 0, got {self.accel_var!r}")
        object.__setattr__(self, "measurement_cov",
                           tuple(tuple(float(v) for v in row) for row in cov))
        object.__setattr__(self, "accel_var", float(self.accel_var))

    @classmethod
    def from_params(cls, params: PerceptionParams) -> KalmanNoise:
        """The fixed noise of ``params`` (isotropic ``measurement_sigma``, ``process_noise``)."""
        s2 = float(params.measurement_sigma) ** 2
        return cls(((s2, 0.0), (0.0, s2)), float(params.process_noise))

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-ready form (``measurement_cov`` as nested lists)."""
        return {"measurement_cov": [list(r) for r in self.measurement_cov],
                "accel_var": self.accel_var}


def kalman_model(dt: float, params: PerceptionParams,
                 noise: KalmanNoise | None = None) -> KalmanModel:
    """Return the Kalman matrices for a step of ``dt`` seconds, with the noise of ``noise``
    (default: the fixed noise of ``params``, :meth:`KalmanNoise.from_params`)."""
    if noise is None:
        noise = KalmanNoise.from_params(params)
    f1 = np.array([[1.0, dt], [0.0, 1.0]])
    F = np.kron(np.eye(2), f1)
    H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    Q = Q_discrete_white_noise(dim=2, dt=dt, var=noise.accel_var, block_size=2)
    R = np.asarray(noise.measurement_cov, dtype=np.float64)
    P0 = np.diag([0.0, params.init_velocity_sigma**2] * 2)
    P0[np.ix_([0, 2], [0, 2])] = R
    return KalmanModel(F, H, np.asarray(Q, dtype=np.float64), R, P0)


def kf_predict(x: np.ndarray, P: np.ndarray, model: KalmanModel) -> tuple[np.ndarray, np.ndarray]:
    """Batched Kalman predict of states ``x`` [N, 4] and covariances ``P`` [N, 4, 4]."""
    F = model.F
    x = np.einsum("ij,nj->ni", F, x)
    FP = np.einsum("ij,njk->nik", F, P)
    P = np.einsum("nij,kj->nik", FP, F) + model.Q
    return x, P


def kf_update(x: np.ndarray, P: np.ndarray, z: np.ndarray,
              model: KalmanModel) -> tuple[np.ndarray, np.ndarray]:
    """Batched Kalman update with measurements ``z`` [N, 2] (Joseph form, as filterpy)."""
    H, R = model.H, model.R
    y = z - np.einsum("ij,nj->ni", H, x)
    PHt = np.einsum("nij,kj->nik", P, H)  # [N, 4, 2]
    S = np.einsum("ij,njk->nik", H, PHt) + R  # [N, 2, 2]
    det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
    S_inv = np.empty_like(S)
    S_inv[:, 0, 0] = S[:, 1, 1] / det
    S_inv[:, 1, 1] = S[:, 0, 0] / det
    S_inv[:, 0, 1] = -S[:, 0, 1] / det
    S_inv[:, 1, 0] = -S[:, 1, 0] / det
    K = np.einsum("nij,njk->nik", PHt, S_inv)  # [N, 4, 2]
    x = x + np.einsum("nij,nj->ni", K, y)
    I_KH = np.eye(4) - np.einsum("nij,jk->nik", K, H)
    A = np.einsum("nij,njk->nik", I_KH, P)
    KR = np.einsum("nij,jk->nik", K, R)
    P = np.einsum("nij,nkj->nik", A, I_KH) + np.einsum("nij,nkj->nik", KR, K)
    return x, P


@dataclass(frozen=True, eq=False)
class Tracks:
    """Confirmed tracks of every window.  ``track_id`` numbers the tracks of one window in
    birth order (0, 1, ...; ids of unconfirmed tracks are skipped)."""

    window: np.ndarray  # int64 [M]
    track_id: np.ndarray  # int64 [M]
    xy: np.ndarray  # float64 [M, S, 2], NaN where no point
    heading: np.ndarray  # float64 [M, S], NaN where no point
    score: np.ndarray  # float64 [M] track confidence
    det_index: np.ndarray  # int64 [M, S] the detection (row of the input) of each point, -1


def bev_iou(a: np.ndarray, b: np.ndarray, size: float) -> np.ndarray:
    """IoU of axis-aligned squares of side ``size`` centred at ``a`` and ``b`` [..., 2]."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    inter = np.clip(size - d[..., 0], 0.0, None) * np.clip(size - d[..., 1], 0.0, None)
    return inter / (2.0 * size * size - inter)


def _pairs_by_window(track_win: np.ndarray, det_win: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (track, detection) index pairs sharing a window; ``track_win`` must be sorted.

    Returns ``(track index, detection index, local track index within its window)``, sorted by
    detection (so by window when ``det_win`` is sorted), then track.
    """
    lo = np.searchsorted(track_win, det_win, side="left")
    hi = np.searchsorted(track_win, det_win, side="right")
    cnt = hi - lo
    total = int(cnt.sum())
    det_idx = np.repeat(np.arange(len(det_win)), cnt)
    local = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    trk_idx = np.repeat(lo, cnt) + local
    return trk_idx, det_idx, local


def _assign(pair_trk: np.ndarray, pair_det: np.ndarray, iou: np.ndarray, pair_win: np.ndarray,
            trk_local: np.ndarray, det_local: np.ndarray, n_trk: int,
            n_det: int) -> tuple[np.ndarray, np.ndarray]:
    """Maximum-IoU assignment per window over candidate pairs (all with IoU >= threshold).

    ``trk_local`` / ``det_local`` number a pair's track / detection within its window.
    """
    trk_deg = np.bincount(pair_trk, minlength=n_trk)
    det_deg = np.bincount(pair_det, minlength=n_det)
    conflict_pair = (trk_deg[pair_trk] > 1) | (det_deg[pair_det] > 1)
    if not conflict_pair.any():
        return pair_trk, pair_det
    bad_win = np.unique(pair_win[conflict_pair])
    in_bad = np.isin(pair_win, bad_win)
    keep_t = [pair_trk[~in_bad]]
    keep_d = [pair_det[~in_bad]]
    idx = np.nonzero(in_bad)[0]
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(pair_win[idx])) + 1, [len(idx)]])
    tl_all, dl_all, iou_all = trk_local[idx], det_local[idx], iou[idx]
    t_all, d_all = pair_trk[idx], pair_det[idx]
    for g0, g1 in zip(bounds[:-1], bounds[1:], strict=True):
        tl, dl = tl_all[g0:g1], dl_all[g0:g1]
        t0, d0 = tl.min(), dl.min()
        tl = tl - t0
        dl = dl - d0
        m = np.zeros((tl.max() + 1, dl.max() + 1))
        m[tl, dl] = iou_all[g0:g1]
        ri, ci = linear_sum_assignment(m, maximize=True)
        ok = m[ri, ci] > 0
        # map local indices back to global ones
        lut_t = np.full(m.shape[0], -1, dtype=np.int64)
        lut_t[tl] = t_all[g0:g1]
        lut_d = np.full(m.shape[1], -1, dtype=np.int64)
        lut_d[dl] = d_all[g0:g1]
        keep_t.append(lut_t[ri[ok]])
        keep_d.append(lut_d[ci[ok]])
    return np.concatenate(keep_t), np.concatenate(keep_d)


def track_windows(det_window: np.ndarray, det_step: np.ndarray, det_xy: np.ndarray,
                  det_heading: np.ndarray, n_windows: int, dt: float,
                  params: PerceptionParams, n_steps: int = 8,
                  det_score: np.ndarray | None = None,
                  noise: KalmanNoise | None = None) -> Tracks:
    """Track the detections of every window independently over ``n_steps`` steps.

    Detections are rows ``(det_window, det_step, det_xy [D, 2], det_heading, det_score)``
    (scores default to 1); ``dt`` is the seconds per step; ``noise`` the Kalman noise (default:
    the fixed noise of ``params``).  Returns the confirmed tracks, ordered by window then track
    id.
    """
    det_window = np.asarray(det_window, dtype=np.int64)
    det_step = np.asarray(det_step, dtype=np.int64)
    det_xy = np.asarray(det_xy, dtype=np.float64).reshape(-1, 2)
    det_heading = np.asarray(det_heading, dtype=np.float64)
    det_score = (np.ones(len(det_window)) if det_score is None
                 else np.asarray(det_score, dtype=np.float64))
    model = kalman_model(dt, params, noise)
    nmax = len(det_window)
    win = np.zeros(nmax, dtype=np.int64)
    x = np.zeros((nmax, 4))
    P = np.zeros((nmax, 4, 4))
    hits = np.zeros(nmax, dtype=np.int64)
    score_sum = np.zeros(nmax)
    miss = np.zeros(nmax, dtype=np.int64)
    alive = np.zeros(nmax, dtype=bool)
    out_xy = np.full((nmax, n_steps, 2), np.nan)
    out_hd = np.full((nmax, n_steps), np.nan)
    out_det = np.full((nmax, n_steps), -1, dtype=np.int64)
    used = np.zeros(nmax, dtype=bool)
    n_tracks = 0
    order = np.lexsort((det_window, det_step))  # by step, then window
    step_sorted = det_step[order]
    bounds = np.searchsorted(step_sorted, np.arange(n_steps + 1))
    for k in range(n_steps):
        dets = order[bounds[k]:bounds[k + 1]]  # sorted by window
        live = np.nonzero(alive[:n_tracks])[0]
        if len(live):
            x[live], P[live] = kf_predict(x[live], P[live], model)
            live = live[np.argsort(win[live], kind="stable")]
        matched_t = np.zeros(0, dtype=np.int64)
        matched_d = np.zeros(0, dtype=np.int64)
        if len(live) and len(dets):
            dwin = det_window[dets]
            lt, ld, tloc = _pairs_by_window(win[live], dwin)
            iou = bev_iou(x[live[lt]][:, [0, 2]], det_xy[dets[ld]], params.track_box_size)
            cand = (iou >= params.iou_threshold) & (iou > 0)
            lt, ld, tloc, iou = lt[cand], ld[cand], tloc[cand], iou[cand]
            if len(lt):
                # detections of a window are contiguous in ``dets``
                dloc = ld - np.searchsorted(dwin, dwin[ld], side="left")
                at, ad = _assign(lt, ld, iou, dwin[ld], tloc, dloc, len(live), len(dets))
                matched_t = live[at]
                matched_d = dets[ad]
        if len(matched_t):
            z = det_xy[matched_d]
            x[matched_t], P[matched_t] = kf_update(x[matched_t], P[matched_t], z, model)
            hits[matched_t] += 1
            score_sum[matched_t] += det_score[matched_d]
            out_xy[matched_t, k] = x[matched_t][:, [0, 2]]
            out_hd[matched_t, k] = det_heading[matched_d]
            out_det[matched_t, k] = matched_d
        miss[live] += 1
        miss[matched_t] = 0
        alive[live[miss[live] > params.max_age]] = False
        # births from unmatched detections
        used[matched_d] = True
        new_d = dets[~used[dets] & (det_score[dets] >= params.birth_score)]
        nb = len(new_d)
        if nb:
            sl = slice(n_tracks, n_tracks + nb)
            win[sl] = det_window[new_d]
            x[sl] = 0.0
            x[sl, 0] = det_xy[new_d, 0]
            x[sl, 2] = det_xy[new_d, 1]
            P[sl] = model.P0
            hits[sl] = 1
            score_sum[sl] = det_score[new_d]
            miss[sl] = 0
            alive[sl] = True
            out_xy[sl, k] = det_xy[new_d]
            out_hd[sl, k] = det_heading[new_d]
            out_det[sl, k] = new_d
            n_tracks += nb
    # numbering: birth order within each window; keep confirmed tracks
    idx = np.arange(n_tracks)
    by_win = np.lexsort((idx, win[:n_tracks]))
    w_sorted = win[by_win]
    first = np.searchsorted(w_sorted, w_sorted, side="left")
    tid = np.empty(n_tracks, dtype=np.int64)
    tid[by_win] = np.arange(n_tracks) - first
    keep = by_win[hits[by_win] >= params.min_hits]
    return Tracks(win[keep].copy(), tid[keep], out_xy[keep], out_hd[keep],
                  score_sum[keep] / np.maximum(hits[keep], 1), out_det[keep])
