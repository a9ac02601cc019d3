"""Tracking quality of the simulated tracker against the visible ground truth (py-motmetrics).

Per window, over its 8 observed frames: the GT objects of a frame are the pedestrians feasibly
visible in it (>= ``min_pixels`` instance-segmentation pixels, the ego excluded), the hypotheses
are the tracker's tracks with a point in it; a GT-hypothesis pair can match when their ground-plane
distance is below ``max_dist`` metres.  Every window is its own sequence (tracks live per window).
The counts of a set of windows add up, so per-window count vectors are summed into MOTA, MOTP,
IDF1 and ID switches of a split.
"""

from __future__ import annotations

import numpy as np

from t2fpv_bench.batch import OBS_LEN
from t2fpv_bench.card.table2 import AMOTA_DIST, COUNT_FIELDS, TRACK_SCORE_GRID, detection_records
from t2fpv_bench.dataset.assemble import MIN_PIXELS
from t2fpv_bench.raw import RawTrajectories

#: Largest GT-track distance (metres) that counts as a match.
MAX_DIST = 1.0
#: Windows evaluated per fold and split (evenly spaced over its scenes; all when fewer).
EVAL_WINDOWS = 200
_METRICS = ["num_objects", "num_matches", "num_switches", "num_false_positives", "num_misses",
            "motp", "idtp", "idfp", "idfn"]


def group_counts(traj: RawTrajectories, windows: np.ndarray, perc: object,
                 groups: list[np.ndarray], min_pixels: int = MIN_PIXELS,
                 max_dist: float = MAX_DIST, identity: bool = True) -> np.ndarray:
    """Return float64 [len(groups), 9] motmetrics counts
    (:data:`~t2fpv_bench.card.table2.COUNT_FIELDS`), one row per group of windows (indices into
    ``windows``) from the perception output ``perc``.

    The windows of a group are scored as one motmetrics sequence in which every window has its
    own frames and its own object and hypothesis ids, so nothing carries over between windows
    and the counts equal the sums of the windows' own counts (IDF1's global assignment splits
    into independent per-window problems), at a fraction of the cost of one sequence each.
    Without ``identity`` the IDF1 counts (``idtp``, ``idfp``, ``idfn``) are not computed (0).
    """
    import motmetrics as mm

    out = np.zeros((len(groups), len(COUNT_FIELDS)))
    if not any(len(g) for g in groups):
        return out
    mh = mm.metrics.create()
    metrics = _METRICS if identity else _METRICS[:6]
    vis_window = np.asarray(perc.vis_window, dtype=np.int64)
    vis_ped = np.asarray(perc.vis_ped, dtype=np.int64)
    vis_ok = np.asarray(perc.vis_pixels) >= min_pixels
    trk_window = np.asarray(perc.trk_window, dtype=np.int64)
    trk_xy = np.asarray(perc.trk_xy, dtype=np.float64)
    trk_id = np.asarray(perc.trk_id, dtype=np.int64)
    stride = int(max(len(traj.ped_ids), int(trk_id.max(initial=0)) + 1))
    v_order = np.argsort(vis_window, kind="stable")
    v_first = np.searchsorted(vis_window[v_order], np.arange(len(windows) + 1))
    t_order = np.argsort(trk_window, kind="stable")
    t_first = np.searchsorted(trk_window[t_order], np.arange(len(windows) + 1))
    for gi, group in enumerate(groups):
        group = np.asarray(group, dtype=np.int64)
        if not len(group):
            continue
        acc = mm.MOTAccumulator(auto_id=False)
        # the windows of a group share frame k (one update per step, not per window): ids are
        # namespaced by window and pairs of different windows can never match (NaN), so the
        # per-frame assignment splits into the windows' own problems
        g_win, g_ped, h_win, h_pos = [], [], [], []
        for j, w in enumerate(group):
            v = v_order[v_first[w]:v_first[w + 1]]
            g_win.append(np.full(len(v), j))
            g_ped.append(v)
            t = t_order[t_first[w]:t_first[w + 1]]
            h_win.append(np.full(len(t), j))
            h_pos.append(t)
        gj, gv = np.concatenate(g_win), np.concatenate(g_ped)
        hj, ht = np.concatenate(h_win), np.concatenate(h_pos)
        keep = vis_ped[gv] != windows[group[gj], 0]
        gj, gv = gj[keep], gv[keep]
        g_start = windows[group[gj], 1]
        for k in range(OBS_LEN):
            gxy = traj.xy[g_start + k, vis_ped[gv]]
            go = vis_ok[gv, k] & ~np.isnan(gxy[:, 0])  # visible only if present
            hxy = trk_xy[ht, k]
            ho = ~np.isnan(hxy).any(axis=-1)
            d2 = mm.distances.norm2squared_matrix(gxy[go], hxy[ho], max_d2=max_dist**2)
            if d2.size:
                d2[gj[go][:, None] != hj[ho][None, :]] = np.nan
            acc.update((gj[go] * stride + vis_ped[gv[go]]).tolist(),
                       (hj[ho] * stride + trk_id[ht[ho]]).tolist(), np.sqrt(d2), frameid=k)
        res = mh.compute(acc, metrics=metrics, name="g").iloc[0]
        matched = float(res["num_matches"] + res["num_switches"])
        motp = float(res["motp"]) if matched else 0.0
        out[gi] = [res["num_objects"], res["num_matches"], res["num_switches"],
                   res["num_false_positives"], res["num_misses"], motp * matched,
                   *((res["idtp"], res["idfp"], res["idfn"]) if identity else (0, 0, 0))]
    return out


def window_counts(traj: RawTrajectories, windows: np.ndarray, perc: object,
                  which: np.ndarray, min_pixels: int = MIN_PIXELS,
                  max_dist: float = MAX_DIST) -> np.ndarray:
    """Return float64 [len(which), 9] counts of each window ``which`` on its own."""
    return group_counts(traj, windows, perc, [np.array([w]) for w in np.asarray(which)],
                        min_pixels, max_dist)


def summarize_counts(counts: np.ndarray) -> dict[str, float | int]:
    """Turn summed window counts into MOTA, MOTP (metres), IDF1 and ID switches."""
    c = dict(zip(COUNT_FIELDS, np.asarray(counts, dtype=np.float64).sum(axis=0), strict=True))
    matched = c["num_matches"] + c["num_switches"]
    n_obj = c["num_objects"]
    id_den = 2 * c["idtp"] + c["idfp"] + c["idfn"]
    return {
        "mota": float(1 - (c["num_misses"] + c["num_false_positives"] + c["num_switches"]) / n_obj)
        if n_obj else float("nan"),
        "motp": float(c["dist_sum"] / matched) if matched else float("nan"),
        "idf1": float(2 * c["idtp"] / id_den) if id_den else float("nan"),
        "id_switches": int(c["num_switches"]),
        "num_gt_points": int(n_obj),
    }


def _score_filtered(perc: object, threshold: float) -> object:
    """The perception output with only the tracks of confidence >= ``threshold``."""
    from types import SimpleNamespace

    keep = np.asarray(perc.trk_score) >= threshold
    return SimpleNamespace(vis_window=perc.vis_window, vis_ped=perc.vis_ped,
                           vis_pixels=perc.vis_pixels, trk_window=perc.trk_window[keep],
                           trk_xy=perc.trk_xy[keep], trk_id=perc.trk_id[keep])


def amota_group_counts(traj: RawTrajectories, windows: np.ndarray, perc: object,
                       groups: list[np.ndarray]) -> np.ndarray:
    """Return float64 [len(groups), len(TRACK_SCORE_GRID), 9] counts of each group with the
    tracks of confidence >= each threshold, matched within the AMOTA gate (2 m); the IDF1
    counts (unused by AMOTA) are 0."""
    out = np.zeros((len(groups), len(TRACK_SCORE_GRID), len(COUNT_FIELDS)))
    for j, thr in enumerate(TRACK_SCORE_GRID):
        out[:, j] = group_counts(traj, windows, _score_filtered(perc, thr), groups,
                                 max_dist=AMOTA_DIST, identity=False)
    return out


def group_detection_records(traj: RawTrajectories, windows: np.ndarray,
                            groups: list[np.ndarray], params: object,
                            seed: int) -> list[dict[str, np.ndarray]]:
    """Per group, the detection records (:func:`~t2fpv_bench.card.table2.detection_records`)
    of the distinct images of its windows' observed frames."""
    from t2fpv_bench.perception import perceive_images, scene_headings

    out = []
    if not any(len(g) for g in groups):
        return [detection_records_empty() for _ in groups]
    yaw = scene_headings(traj, params)
    n_frames = len(traj.frames)
    for group in groups:
        w = windows[np.asarray(group, dtype=np.int64)]
        key = np.unique((w[:, 0][:, None] * n_frames + w[:, 1][:, None]
                         + np.arange(OBS_LEN)[None, :]).ravel())
        img = perceive_images(traj, key // n_frames, key % n_frames, params, seed, yaw=yaw)
        out.append(detection_records(img, traj, yaw, params, MIN_PIXELS))
    return out


def detection_records_empty() -> dict[str, np.ndarray]:
    """Detection records of no image."""
    return {"score": np.zeros(0), "match_2d": np.zeros(0, np.int8),
            "match_bev": np.zeros(0, np.int8), "num_gt": np.zeros(1, np.int64)}
