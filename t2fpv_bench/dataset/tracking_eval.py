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
from t2fpv_bench.dataset.assemble import MIN_PIXELS
from t2fpv_bench.raw import RawTrajectories

#: Largest GT-track distance (metres) that counts as a match.
MAX_DIST = 1.0
#: Windows evaluated per fold and split (evenly spaced over its scenes; all when fewer).
EVAL_WINDOWS = 200
#: The count vector of one window.
COUNT_FIELDS = ("num_objects", "num_matches", "num_switches", "num_false_positives",
                "num_misses", "dist_sum", "idtp", "idfp", "idfn")
_METRICS = ["num_objects", "num_matches", "num_switches", "num_false_positives", "num_misses",
            "motp", "idtp", "idfp", "idfn"]


def window_counts(traj: RawTrajectories, windows: np.ndarray, perc: object,
                  which: np.ndarray, min_pixels: int = MIN_PIXELS,
                  max_dist: float = MAX_DIST) -> np.ndarray:
    """Return float64 [len(which), 9] motmetrics counts (:data:`COUNT_FIELDS`) of the windows
    ``which`` (indices into ``windows``) from the perception output ``perc``."""
    import motmetrics as mm

    which = np.asarray(which, dtype=np.int64)
    out = np.zeros((len(which), len(COUNT_FIELDS)))
    if not len(which):
        return out
    mh = mm.metrics.create()
    vis_window = np.asarray(perc.vis_window, dtype=np.int64)
    vis_ped = np.asarray(perc.vis_ped, dtype=np.int64)
    vis_ok = np.asarray(perc.vis_pixels) >= min_pixels
    trk_window = np.asarray(perc.trk_window, dtype=np.int64)
    trk_xy = np.asarray(perc.trk_xy, dtype=np.float64)
    trk_id = np.asarray(perc.trk_id, dtype=np.int64)
    for i, w in enumerate(which):  # a small motmetrics sequence per evaluated window
        start = int(windows[w, 1])
        v = np.nonzero((vis_window == w) & (vis_ped != windows[w, 0]))[0]
        t = np.nonzero(trk_window == w)[0]
        acc = mm.MOTAccumulator(auto_id=True)
        for k in range(OBS_LEN):
            g = v[vis_ok[v, k]]
            g = g[~np.isnan(traj.xy[start + k, vis_ped[g], 0])]  # visible only where present
            h = t[~np.isnan(trk_xy[t, k]).any(axis=-1)]
            gxy = traj.xy[start + k, vis_ped[g]]
            hxy = trk_xy[h, k]
            d2 = mm.distances.norm2squared_matrix(gxy, hxy, max_d2=max_dist**2)
            acc.update(vis_ped[g].tolist(), trk_id[h].tolist(), np.sqrt(d2))
        res = mh.compute(acc, metrics=_METRICS, name="w").iloc[0]
        matched = float(res["num_matches"] + res["num_switches"])
        motp = float(res["motp"]) if matched else 0.0
        out[i] = [res["num_objects"], res["num_matches"], res["num_switches"],
                  res["num_false_positives"], res["num_misses"], motp * matched,
                  res["idtp"], res["idfp"], res["idfn"]]
    return out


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
