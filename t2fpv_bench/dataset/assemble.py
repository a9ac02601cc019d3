"""Scene assembly: from windows (+ perception output) to scenes of agent rows.

One scene per ego window: row 0 is the ego (perfect history and future), then the agents it
"detected", ordered by pedestrian id.  For the ``sim`` source those are the tracker's tracks
matched to visible ground truth (docs/reference.md, "Data"):

* tracks with fewer than ``min_track_points`` (3) valid points among the 8 observed are dropped,
  the rest filled with :func:`t2fpv_bench.interp.fill_linear`;
* GT candidates: other pedestrians with >= ``min_pixels`` (100) visible pixels in >=
  ``min_visible_frames`` (3) observed frames and present in all 20 frames;
* Hungarian assignment (scipy) on the mean Euclidean distance over the 8 observed steps between
  GT history and filled track history, no gating; unmatched tracks and GT are dropped.

For the ``bev`` source every other pedestrian with all 20 frames is a detection with a perfect
history.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from t2fpv_bench.batch import OBS_LEN, PRED_LEN, scene_rows
from t2fpv_bench.dataset.windows import SEQ_LEN, full_track_mask
from t2fpv_bench.interp import fill_linear
from t2fpv_bench.raw import RawTrajectories

#: Tracks need this many valid observed points (the reference's k).
MIN_TRACK_POINTS = 3
#: A GT pedestrian is feasibly visible in a frame with at least this many pixels (P).
MIN_PIXELS = 100
#: ... in at least this many observed frames (k).
MIN_VISIBLE_FRAMES = 3


@dataclass(frozen=True, eq=False)
class Scenes:
    """Assembled scenes of one raw file, one per window row (scene ``s`` = window ``s``).

    Rows of scene ``s`` are ``scene_start[s]:scene_start[s + 1]``; its first row is the ego.
    """

    scene_start: np.ndarray  # int64 [S + 1]
    obs: np.ndarray  # float32 [A, 8, 2]
    valid: np.ndarray  # bool [A, 8]
    heading: np.ndarray  # float32 [A, 8]
    gt_hist: np.ndarray  # float32 [A, 8, 2]
    gt_fut: np.ndarray  # float32 [A, 12, 2]
    is_ego: np.ndarray  # bool [A]
    agent_id: np.ndarray  # int64 [A]
    #: int64 [A]: observed points that are the row's own pedestrian's detections (the source
    #: identity of the tracker's points; not written to the dataset, for the card)
    own_points: np.ndarray

    @property
    def num_scenes(self) -> int:
        """Number of scenes."""
        return len(self.scene_start) - 1

    def select(self, scenes: np.ndarray) -> Scenes:
        """Return the given scenes, in the given order."""
        rows, start = scene_rows(self.scene_start, scenes)
        out: dict[str, Any] = {"scene_start": start}
        for f in fields(self):
            if f.name != "scene_start":
                out[f.name] = getattr(self, f.name)[rows]
        return Scenes(**out)


def concat_scenes(parts: list[Scenes]) -> Scenes:
    """Concatenate scene sets (scene order preserved)."""
    if not parts:
        return empty_scenes()
    lengths = np.concatenate([np.diff(p.scene_start) for p in parts])
    out: dict[str, Any] = {
        "scene_start": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    }
    for f in fields(Scenes):
        if f.name != "scene_start":
            out[f.name] = np.concatenate([getattr(p, f.name) for p in parts])
    return Scenes(**out)


def empty_scenes() -> Scenes:
    """Return a set of zero scenes."""
    return Scenes(
        scene_start=np.zeros(1, np.int64),
        obs=np.zeros((0, OBS_LEN, 2), np.float32),
        valid=np.zeros((0, OBS_LEN), bool),
        heading=np.zeros((0, OBS_LEN), np.float32),
        gt_hist=np.zeros((0, OBS_LEN, 2), np.float32),
        gt_fut=np.zeros((0, PRED_LEN, 2), np.float32),
        is_ego=np.zeros(0, bool),
        agent_id=np.zeros(0, np.int64),
        own_points=np.zeros(0, np.int64),
    )


def _gt_track(traj: RawTrajectories, start: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Return float64 [N, 20, 2]: the GT positions of pedestrians ``col`` in windows ``start``."""
    t = np.asarray(start, dtype=np.int64)[:, None] + np.arange(SEQ_LEN)
    return traj.xy[t, np.asarray(col, dtype=np.int64)[:, None]]


def _rows(traj: RawTrajectories, windows: np.ndarray, row_window: np.ndarray,
          row_col: np.ndarray, row_is_ego: np.ndarray, obs: np.ndarray, valid: np.ndarray,
          heading: np.ndarray, own_points: np.ndarray | None = None) -> Scenes:
    """Order rows by (window, not ego, pedestrian id) and pack them as :class:`Scenes`
    (``own_points`` default: every valid point is the row's own, perfect identity)."""
    if own_points is None:
        own_points = np.asarray(valid, bool).sum(axis=1)
    order = np.lexsort((row_col, ~row_is_ego, row_window))
    row_window = row_window[order]
    gt = _gt_track(traj, windows[row_window, 1], row_col[order])
    counts = np.bincount(row_window, minlength=len(windows))
    return Scenes(
        scene_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        obs=obs[order].astype(np.float32),
        valid=valid[order].astype(bool),
        heading=heading[order].astype(np.float32),
        gt_hist=gt[:, :OBS_LEN].astype(np.float32),
        gt_fut=gt[:, OBS_LEN:].astype(np.float32),
        is_ego=row_is_ego[order].astype(bool),
        agent_id=traj.ped_ids[row_col[order]].astype(np.int64),
        own_points=np.asarray(own_points, dtype=np.int64)[order],
    )


def gt_candidates(traj: RawTrajectories, windows: np.ndarray, vis_window: np.ndarray,
                  vis_ped: np.ndarray, vis_pixels: np.ndarray, min_pixels: int = MIN_PIXELS,
                  min_visible_frames: int = MIN_VISIBLE_FRAMES) -> np.ndarray:
    """Return bool [V]: visibility row ``v`` is a GT candidate of its window.

    A candidate is another pedestrian than the ego, feasibly visible (>= ``min_pixels``) in >=
    ``min_visible_frames`` observed frames and present in all 20 frames of the window.
    """
    vis_window = np.asarray(vis_window, dtype=np.int64)
    vis_ped = np.asarray(vis_ped, dtype=np.int64)
    full = full_track_mask(traj.present)
    start = windows[vis_window, 1]
    enough = (np.asarray(vis_pixels) >= min_pixels).sum(axis=1) >= min_visible_frames
    return enough & full[start, vis_ped] & (vis_ped != windows[vis_window, 0])


def match_tracks(cand_window: np.ndarray, cand_hist: np.ndarray, trk_window: np.ndarray,
                 trk_hist: np.ndarray, num_windows: int) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian matching of GT candidates to (filled) tracks, separately in every window.

    ``cand_hist`` [G, 8, 2] and ``trk_hist`` [M, 8, 2]; the cost of a pair is the mean
    Euclidean distance over the 8 steps.  Return index arrays ``(cand, trk)`` of the matches.
    """
    cand_window = np.asarray(cand_window, dtype=np.int64)
    trk_window = np.asarray(trk_window, dtype=np.int64)
    g_order = np.argsort(cand_window, kind="stable")
    t_order = np.argsort(trk_window, kind="stable")
    gw = cand_window[g_order]
    gc = np.bincount(gw, minlength=num_windows)
    tc = np.bincount(trk_window, minlength=num_windows)
    t_first = np.concatenate([[0], np.cumsum(tc)])[:-1]
    # all (candidate, track) pairs of the same window, grouped by window then candidate
    reps = tc[gw]
    pair_g = np.repeat(np.arange(len(gw)), reps)
    pair_first = np.repeat(np.cumsum(reps) - reps, reps)
    pair_t = t_first[gw[pair_g]] + (np.arange(len(pair_g)) - pair_first)
    diff = cand_hist[g_order[pair_g]] - trk_hist[t_order[pair_t]]
    cost = np.sqrt((diff**2).sum(axis=-1)).mean(axis=-1)
    pairs_per_window = gc * tc
    p_first = np.concatenate([[0], np.cumsum(pairs_per_window)])
    g_first = np.concatenate([[0], np.cumsum(gc)])
    out_g: list[np.ndarray] = []
    out_t: list[np.ndarray] = []
    for w in np.nonzero(pairs_per_window)[0]:  # one small assignment problem per window
        block = cost[p_first[w]:p_first[w + 1]].reshape(gc[w], tc[w])
        r, c = linear_sum_assignment(block)
        out_g.append(g_order[g_first[w] + r])
        out_t.append(t_order[t_first[w] + c])
    if not out_g:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_g).astype(np.int64), np.concatenate(out_t).astype(np.int64)


def assemble_sim(traj: RawTrajectories, windows: np.ndarray, perc: Any,
                 min_track_points: int = MIN_TRACK_POINTS, min_pixels: int = MIN_PIXELS,
                 min_visible_frames: int = MIN_VISIBLE_FRAMES) -> Scenes:
    """Assemble the scenes of ``windows`` (int64 [W, 2] rows ``(ego col, start row)``) from the
    perception output ``perc`` (a ``WindowPerception``)."""
    windows = np.asarray(windows, dtype=np.int64)
    w_n = len(windows)
    if w_n == 0:
        return empty_scenes()
    # GT candidates and their GT histories
    vis_window = np.asarray(perc.vis_window, dtype=np.int64)
    vis_ped = np.asarray(perc.vis_ped, dtype=np.int64)
    cand = gt_candidates(traj, windows, vis_window, vis_ped, perc.vis_pixels, min_pixels,
                         min_visible_frames)
    c_window = vis_window[cand]
    c_ped = vis_ped[cand]
    c_hist = _gt_track(traj, windows[c_window, 1], c_ped)[:, :OBS_LEN]
    # tracks with enough points, filled
    trk_xy = np.asarray(perc.trk_xy, dtype=np.float64)
    trk_valid = ~np.isnan(trk_xy).any(axis=-1)
    keep = trk_valid.sum(axis=1) >= min_track_points
    t_idx = np.nonzero(keep)[0]
    t_window = np.asarray(perc.trk_window, dtype=np.int64)[t_idx]
    t_filled = fill_linear(trk_xy[t_idx], trk_valid[t_idx])
    mg, mt = match_tracks(c_window, c_hist, t_window, t_filled, w_n)
    m_trk = t_idx[mt]
    # rows: egos then matched tracks
    ego_w = np.arange(w_n)
    ego_col = windows[:, 0]
    ego_hist = _gt_track(traj, windows[:, 1], ego_col)[:, :OBS_LEN]
    det_heading = np.where(trk_valid[m_trk], np.asarray(perc.trk_heading)[m_trk], np.nan)
    own = _own_points(perc, m_trk, c_ped[mg])
    return _rows(
        traj,
        windows,
        row_window=np.concatenate([ego_w, c_window[mg]]),
        row_col=np.concatenate([ego_col, c_ped[mg]]),
        row_is_ego=np.concatenate([np.ones(w_n, bool), np.zeros(len(mg), bool)]),
        obs=np.concatenate([ego_hist, trk_xy[m_trk]]),
        valid=np.concatenate([np.ones((w_n, OBS_LEN), bool), trk_valid[m_trk]]),
        heading=np.concatenate([np.asarray(perc.ego_heading, dtype=np.float64), det_heading]),
        own_points=np.concatenate([np.full(w_n, OBS_LEN, np.int64), own]),
    )


def _own_points(perc: Any, trk: np.ndarray, ped: np.ndarray) -> np.ndarray:
    """int64 [len(trk)]: points of tracks ``trk`` that are detections of pedestrian columns
    ``ped`` (a perception without ``trk_det`` counts every point as its own)."""
    trk_det = getattr(perc, "trk_det", None)
    if trk_det is None:
        return (~np.isnan(np.asarray(perc.trk_xy)[trk]).any(axis=-1)).sum(axis=1)
    idx = np.asarray(trk_det)[trk]  # [m, 8]
    src = np.where(idx >= 0, np.asarray(perc.det_ped)[np.maximum(idx, 0)], -2)
    return (src == np.asarray(ped)[:, None]).sum(axis=1)


def assemble_bev(traj: RawTrajectories, windows: np.ndarray, heading: np.ndarray) -> Scenes:
    """Assemble the top-down control scenes: every other full-track pedestrian is a detection
    with a perfect history.  ``heading`` float [T, P] is every pedestrian's heading per frame
    (the camera heading of the perception model)."""
    windows = np.asarray(windows, dtype=np.int64)
    w_n = len(windows)
    if w_n == 0:
        return empty_scenes()
    full = full_track_mask(traj.present)[windows[:, 1]]  # [W, P]
    row_window, row_col = np.nonzero(full)
    row_is_ego = row_col == windows[row_window, 0]
    start = windows[row_window, 1]
    track = _gt_track(traj, start, row_col)
    steps = start[:, None] + np.arange(OBS_LEN)
    return _rows(
        traj,
        windows,
        row_window=row_window.astype(np.int64),
        row_col=row_col.astype(np.int64),
        row_is_ego=row_is_ego,
        obs=track[:, :OBS_LEN],
        valid=np.ones((len(row_window), OBS_LEN), bool),
        heading=np.asarray(heading, dtype=np.float64)[steps, row_col[:, None]],
    )
