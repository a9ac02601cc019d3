"""Error diagnostics of a ``sim`` split: where the detection history error comes from.

Per split (from its arrays and the raw tables of its files):

* ``wrong_identity_share``: share of detection rows that follow another pedestrian than the GT
  they were matched to: more than half of the row's observed points lie nearer some other
  pedestrian's GT position (at that frame; the ego excluded) than the matched one's;
* ``wrong_identity_error_share``: the share of the summed det history error (filled history vs
  GT, mean over the 8 steps) those rows carry;
* ``wrong_source_share`` / ``wrong_source_error_share`` (with the rows' ``own_points``, from the
  tracker): the same for rows whose track is not mostly made of the matched pedestrian's own
  detections (at most half of its observed points).  In a crowd the nearest-GT test above also
  counts rows whose points are the right person's detections placed nearer a neighbour by the
  localisation error; this one counts only identity errors of the tracker and the matching;
* on correctly identified rows: ``loc_error_observed`` (mean distance of observed points to
  the GT) and ``loc_error_missing`` (of the linearly filled missing points), the latter split
  into points ``before`` the first, ``between`` and ``after`` the last observed point;
* on the observed points of correctly identified rows, per bin of the ego-to-GT distance
  (:data:`DISTANCE_BINS`, metres): the mean signed radial error (positive: estimated too far
  from the ego) and the mean absolute lateral error, with the point count.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from t2fpv_bench.interp import fill_linear
from t2fpv_bench.raw import RawTrajectories

#: Edges (m) of the distance bins of the radial/lateral error.
DISTANCE_BINS = (0.0, 2.4, 5.0, 10.0, 20.0, np.inf)
#: Detection rows per vectorised chunk (bounds the [rows, 8, pedestrians] distance array).
_CHUNK = 2048


def _others_xy(arrays: Mapping[str, np.ndarray], trajs: Sequence[RawTrajectories],
               rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GT positions [R, 8, P, 2] of every pedestrian of each row's file during its window,
    the column of the matched pedestrian [R] and the column of the ego [R] (per file)."""
    fi = arrays["file_index"][rows]
    own, ego = np.zeros(len(rows), np.int64), np.zeros(len(rows), np.int64)
    p_max = max(len(t.ped_ids) for t in trajs)
    xy = np.full((len(rows), 8, p_max, 2), np.nan)
    for f in np.unique(fi):
        t = trajs[f]
        sel = np.nonzero(fi == f)[0]
        start = np.searchsorted(t.frames, arrays["window_start"][rows[sel]])
        steps = start[:, None] + np.arange(8)[None, :]
        xy[sel, :, :len(t.ped_ids)] = t.xy[steps]
        own[sel] = np.searchsorted(t.ped_ids, arrays["agent_id"][rows[sel]])
        ego[sel] = np.searchsorted(t.ped_ids, arrays["ego_id"][rows[sel]])
    return xy, own, ego


def split_diagnostics(arrays: Mapping[str, np.ndarray], trajs: Sequence[RawTrajectories],
                      own_points: np.ndarray | None = None) -> dict[str, object]:
    """Return the diagnostics of one split (see the module docstring); ``trajs[i]`` is the raw
    table of ``arrays["raw_files"][i]``; ``own_points`` int [A] per row (optional).  Values are
    None where undefined."""
    is_ego = np.asarray(arrays["is_ego"], bool)
    det = np.nonzero(~is_ego)[0]
    n_bins = len(DISTANCE_BINS) - 1
    out: dict[str, object] = {"wrong_identity_share": None, "wrong_identity_error_share": None,
                              "loc_error_observed": None, "loc_error_missing": None,
                              "loc_error_missing_before": None,
                              "loc_error_missing_between": None,
                              "loc_error_missing_after": None}
    if own_points is not None:
        out.update({"wrong_source_share": None, "wrong_source_error_share": None})
    if not len(det):
        return out
    scene_of = np.searchsorted(arrays["scene_start"], np.arange(len(is_ego)), side="right") - 1
    ego_row = arrays["scene_start"][scene_of]
    wrong = np.zeros(len(det), bool)
    for c0 in range(0, len(det), _CHUNK):
        rows = det[c0:c0 + _CHUNK]
        xy, own, ego = _others_xy(arrays, trajs, rows)
        obs = np.asarray(arrays["obs"][rows], np.float64)
        d = np.linalg.norm(xy - obs[:, :, None, :], axis=-1)  # [R, 8, P]
        d[np.arange(len(rows)), :, ego] = np.inf
        d = np.nan_to_num(d, nan=np.inf)
        nearest = np.argmin(d, axis=2)
        valid = np.asarray(arrays["valid"][rows], bool)
        other = (nearest != own[:, None]) & valid
        wrong[c0:c0 + len(rows)] = other.sum(axis=1) * 2 > valid.sum(axis=1)
    valid = np.asarray(arrays["valid"][det], bool)
    obs = np.asarray(arrays["obs"][det], np.float64)
    gt = np.asarray(arrays["gt_hist"][det], np.float64)
    filled = fill_linear(obs, valid)
    err = np.linalg.norm(filled - gt, axis=-1)  # [D, 8]
    row_err = err.mean(axis=1)
    out["wrong_identity_share"] = float(wrong.mean())
    out["wrong_identity_error_share"] = (float(row_err[wrong].sum() / row_err.sum())
                                         if row_err.sum() > 0 else None)
    if own_points is not None:
        bad = np.asarray(own_points)[det] * 2 <= valid.sum(axis=1)
        out["wrong_source_share"] = float(bad.mean())
        out["wrong_source_error_share"] = (float(row_err[bad].sum() / row_err.sum())
                                           if row_err.sum() > 0 else None)
    ok = ~wrong
    steps = np.arange(8)[None, :]
    first = np.argmax(valid, axis=1)[:, None]
    last = 7 - np.argmax(valid[:, ::-1], axis=1)[:, None]
    miss = ~valid & ok[:, None]
    parts = {"before": miss & (steps < first), "between": miss & (steps > first)
             & (steps < last), "after": miss & (steps > last)}
    obs_ok = valid & ok[:, None]
    out["loc_error_observed"] = float(err[obs_ok].mean()) if obs_ok.any() else None
    out["loc_error_missing"] = float(err[miss].mean()) if miss.any() else None
    for name, m in parts.items():
        out[f"loc_error_missing_{name}"] = float(err[m].mean()) if m.any() else None
    # signed radial / lateral error by distance from the ego (observed points, right identity)
    ego_xy = np.asarray(arrays["gt_hist"][ego_row[det]], np.float64)
    rel = gt - ego_xy
    dist = np.linalg.norm(rel, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ray = rel / dist[..., None]
    e = obs - gt
    radial = (e * ray).sum(-1)
    lateral = np.abs(e[..., 0] * ray[..., 1] - e[..., 1] * ray[..., 0])
    b = np.clip(np.searchsorted(DISTANCE_BINS, dist, side="right") - 1, 0, n_bins - 1)
    bins = []
    for i in range(n_bins):
        m = obs_ok & (b == i) & (dist > 0)
        bins.append({"lo": DISTANCE_BINS[i],
                     "hi": None if np.isinf(DISTANCE_BINS[i + 1]) else DISTANCE_BINS[i + 1],
                     "points": int(m.sum()),
                     "radial_signed": float(radial[m].mean()) if m.any() else None,
                     "radial_rel": float((radial[m] / dist[m]).mean()) if m.any() else None,
                     "lateral_abs": float(lateral[m].mean()) if m.any() else None})
    out["error_by_distance"] = bins
    return out
