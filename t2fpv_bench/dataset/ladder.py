"""The ablation ladder: perception sources that add one FPV error at a time, ``bev`` to ``sim``.

Every rung keeps the assembly of :mod:`.assemble` (one scene per ego window, the ego as row 0
with a perfect history, then the other pedestrians it "detected", ordered by id; every row has
all 20 GT frames) and adds one error to the rung before it:

========== ============================================================================
rung       a row for ...; its observed points are ...
========== ============================================================================
bev        every other full-track pedestrian; the GT history (no error at all)
fov        every other full-track pedestrian *in view* (its silhouette, ignoring every
           other body, covers >= ``min_pixels`` pixels of the image) in >= k observed
           frames; the GT position where in view, missing elsewhere (field of view only)
occlusion  as ``fov``, with *visible* (>= ``min_pixels`` pixels left after occlusion by
           the bodies in front) for *in view*: the ``sim`` GT candidates (+ occlusion)
detector   every ``occlusion`` row the detector reported in >= k observed frames; the
           detector's own detection of that pedestrian where there is one, missing
           elsewhere; identity known, duplicates and clutter dropped, no tracker
           (+ detector noise, misses)
sim        the tracker's tracks matched to the GT candidates (:func:`assemble_sim`;
           + tracking: identity switches, fragments, Kalman smoothing)
========== ============================================================================

k is :data:`MIN_VISIBLE_FRAMES` (= :data:`MIN_TRACK_POINTS` = 3), ``min_pixels``
:data:`MIN_PIXELS` (100).  "In view" takes the visible pixel count where rasterisation makes it
larger than the silhouette's area (edge pixels), so by construction a step visible in
``occlusion`` is in view in ``fov``: ``fov`` rows are a superset of ``occlusion`` rows, with a
superset of valid points, and their points equal the GT exactly; ``detector`` rows are a subset
of ``occlusion`` rows (same agent ids, their GT unchanged), with the detector's noisy points.
A missing point is NaN in ``obs`` and ``heading`` and False in ``valid``; the heading of a
valid point is the GT heading (``fov``, ``occlusion``) or the detector's (``detector``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from t2fpv_bench.batch import OBS_LEN
from t2fpv_bench.dataset.assemble import (
    MIN_PIXELS,
    MIN_TRACK_POINTS,
    MIN_VISIBLE_FRAMES,
    Scenes,
    _gt_track,
    _rows,
    empty_scenes,
    gt_candidates,
)
from t2fpv_bench.dataset.format import LADDER, RUNG_ADDS
from t2fpv_bench.raw import RawTrajectories

__all__ = ["LADDER", "PERCEIVED_RUNGS", "RUNG_ADDS", "assemble_rung", "detection_points",
           "visible_steps"]

#: The intermediate rungs assembled here (they need the render and detector, not the tracker).
PERCEIVED_RUNGS = ("fov", "occlusion", "detector")


def visible_steps(rung: str, perc: Any, min_pixels: int = MIN_PIXELS) -> np.ndarray:
    """Return bool [V, 8]: visibility row ``v`` (of the ``WindowPerception`` ``perc``) counts
    as seen at each observed step under the rung's notion (``fov``: in view; ``occlusion`` and
    ``detector``: visible after occlusion; see the module docstring)."""
    pixels = np.asarray(perc.vis_pixels)
    if rung == "fov":
        return np.maximum(np.asarray(perc.vis_in_image), pixels) >= min_pixels
    if rung in ("occlusion", "detector"):
        return pixels >= min_pixels
    raise ValueError(f"unknown ladder rung {rung!r}: expected one of {', '.join(PERCEIVED_RUNGS)}")


def detection_points(traj: RawTrajectories, perc: Any, row_window: np.ndarray,
                     row_col: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The detector's own detections of pedestrians ``row_col`` [N] in windows ``row_window``
    [N], per observed step: ``(xy float64 [N, 8, 2], heading float64 [N, 8], found bool
    [N, 8])``, NaN where the detector did not report that pedestrian.  Detections that
    identify nobody (``det_ped`` -1: duplicates, clutter) are ignored."""
    n_peds = traj.present.shape[1]
    det_ped = np.asarray(perc.det_ped, dtype=np.int64)
    real = np.flatnonzero(det_ped >= 0)
    key = ((np.asarray(perc.det_window, dtype=np.int64)[real] * OBS_LEN
            + np.asarray(perc.det_step, dtype=np.int64)[real]) * n_peds + det_ped[real])
    order = np.argsort(key, kind="stable")
    key, src = key[order], real[order]
    want = ((np.asarray(row_window, dtype=np.int64)[:, None] * OBS_LEN + np.arange(OBS_LEN))
            * n_peds + np.asarray(row_col, dtype=np.int64)[:, None])  # [N, 8]
    pos = np.clip(np.searchsorted(key, want), 0, max(len(key) - 1, 0))
    found = key[pos] == want if len(key) else np.zeros(want.shape, dtype=bool)
    hit = src[pos]
    xy = np.where(found[..., None], np.asarray(perc.det_xy, dtype=np.float64)[hit], np.nan)
    heading = np.where(found, np.asarray(perc.det_heading, dtype=np.float64)[hit], np.nan)
    return xy.reshape(-1, OBS_LEN, 2), heading.reshape(-1, OBS_LEN), found


def assemble_rung(rung: str, traj: RawTrajectories, windows: np.ndarray, perc: Any,
                  heading: np.ndarray, min_pixels: int = MIN_PIXELS,
                  min_visible_frames: int = MIN_VISIBLE_FRAMES,
                  min_track_points: int = MIN_TRACK_POINTS) -> Scenes:
    """Assemble the scenes of ``windows`` (int64 [W, 2] rows ``(ego col, start row)``) for an
    intermediate rung (``fov``, ``occlusion`` or ``detector``, see the module docstring) from
    the perception output ``perc`` (a ``WindowPerception``; the tracker's output is not used).
    ``heading`` float [T, P] is every pedestrian's GT heading per frame."""
    windows = np.asarray(windows, dtype=np.int64)
    w_n = len(windows)
    if w_n == 0:
        return empty_scenes()
    seen = visible_steps(rung, perc, min_pixels)  # [V, 8]
    vis_window = np.asarray(perc.vis_window, dtype=np.int64)
    vis_ped = np.asarray(perc.vis_ped, dtype=np.int64)
    cand = gt_candidates(traj, windows, vis_window, vis_ped, seen.astype(np.int32), 1,
                         min_visible_frames)
    c_window, c_ped = vis_window[cand], vis_ped[cand]
    start = windows[c_window, 1]
    steps = start[:, None] + np.arange(OBS_LEN)  # [C, 8] frame rows
    if rung == "detector":
        obs, c_heading, valid = detection_points(traj, perc, c_window, c_ped)
        keep = valid.sum(axis=1) >= min_track_points
        c_window, c_ped = c_window[keep], c_ped[keep]
        obs, c_heading, valid = obs[keep], c_heading[keep], valid[keep]
    else:
        valid = seen[cand]
        gt = _gt_track(traj, start, c_ped)[:, :OBS_LEN]
        obs = np.where(valid[..., None], gt, np.nan)
        gt_heading = np.asarray(heading, dtype=np.float64)[steps, c_ped[:, None]]
        c_heading = np.where(valid, gt_heading, np.nan)
    ego_col = windows[:, 0]
    ego_hist = _gt_track(traj, windows[:, 1], ego_col)[:, :OBS_LEN]
    return _rows(
        traj,
        windows,
        row_window=np.concatenate([np.arange(w_n), c_window]),
        row_col=np.concatenate([ego_col, c_ped]),
        row_is_ego=np.concatenate([np.ones(w_n, bool), np.zeros(len(c_window), bool)]),
        obs=np.concatenate([ego_hist, obs]),
        valid=np.concatenate([np.ones((w_n, OBS_LEN), bool), valid]),
        heading=np.concatenate([np.asarray(perc.ego_heading, dtype=np.float64), c_heading]),
    )
