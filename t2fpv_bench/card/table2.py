"""Detection and tracking quality as in the paper's Table II: AP_2D, AP_BEV, AMOTA, AMOTP.

Detection (per image; the GT are the other pedestrians with >= ``min_pixels`` (100) visible
pixels, as in the paper; bodies drawn with fewer pixels are "ignore" regions: a detection
matching one is neither a true nor a false positive, as COCO treats crowd regions):

* 2D boxes: the GT box is the box of the body's visible pixels (as a box taken from the
  instance segmentation); a detection's box is the detector's 2D box (``det_box``: the visible
  box completed toward the whole body), for clutter the projection of the body it claims
  (``prior_height`` tall, at its estimated position), clipped to the image;
* BEV boxes: axis-aligned squares of side ``2 * body_radius`` in the camera frame, at the GT
  position and at the detection's position;
* matching: greedy by descending score, each detection to the unmatched GT of highest IoU
  (>= 0.5); :func:`average_precision` is the COCO 101-point interpolated AP of the pooled
  detections of a split.

Tracking (nuScenes' AMOTA / AMOTP, after Weng et al. and the nuScenes tracking benchmark):
per track-score threshold the CLEAR MOT counts with a 2 m centre-distance gate; for each
recall target ``r`` of :data:`RECALL_TARGETS` (40 values in [0.1, 1]) the largest threshold of
:data:`TRACK_SCORE_GRID` whose recall ``r'`` reaches ``r`` gives ``MOTAR = max(0, 1 - (IDS + FP
+ FN - (1 - r') P) / (r' P))`` and its MOTP (``r'`` for ``r``: nuScenes interpolates the
threshold so that ``r' = r``); AMOTA is the mean MOTAR, AMOTP the mean MOTP, where a
target is not reached MOTAR is 0 and MOTP the 2 m gate (nuScenes' conventions).  The score
thresholds are a fixed grid (so counts of windows add up) instead of nuScenes' per-recall
interpolation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: IoU of a true positive (the paper's AP_2D and AP_BEV).
IOU_MIN = 0.5
#: The nuScenes centre-distance gate (m) of AMOTA / AMOTP.
AMOTA_DIST = 2.0
#: nuScenes recall targets: 40 values from 0.1 to 1.
RECALL_TARGETS = np.linspace(0.1, 1.0, 40)
#: Track-score thresholds at which the tracking counts are taken.
TRACK_SCORE_GRID = (0.0, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98)
#: The CLEAR MOT / IDF1 count vector of a window (the tracker evaluation's output,
#: :mod:`~t2fpv_bench.card.tracking_eval`, and :func:`amota_amotp`'s input).
COUNT_FIELDS = ("num_objects", "num_matches", "num_switches", "num_false_positives",
                "num_misses", "dist_sum", "idtp", "idfp", "idfn")


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU float64 [N, M] of axis-aligned boxes ``a`` [N, 4] and ``b`` [M, 4] (x0, y0, x1, y1)."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    w = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0],
                                                                     b[None, :, 0]), 0, None)
    h = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1],
                                                                     b[None, :, 1]), 0, None)
    inter = w * h
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def match_image(det_box: np.ndarray, det_score: np.ndarray, gt_box: np.ndarray,
                gt_ignore: np.ndarray, iou_min: float = IOU_MIN) -> np.ndarray:
    """Greedy matching of one image; return int8 [D]: 1 true positive, 0 false positive,
    -1 ignored (matches an ignore region only)."""
    order = np.argsort(-np.asarray(det_score), kind="stable")
    iou = box_iou(det_box, gt_box)
    gt_ignore = np.asarray(gt_ignore, bool)
    taken = np.zeros(len(gt_box), bool)
    out = np.zeros(len(det_score), np.int8)
    for d in order:
        cand = np.where(~taken & ~gt_ignore, iou[d], -1.0)
        g = int(np.argmax(cand)) if len(cand) else -1
        if g >= 0 and cand[g] >= iou_min:
            taken[g] = True
            out[d] = 1
        elif len(cand) and (np.where(gt_ignore, iou[d], 0.0) >= iou_min).any():
            out[d] = -1
    return out


def average_precision(score: np.ndarray, tp: np.ndarray, n_gt: int) -> float:
    """COCO 101-point interpolated average precision of pooled detections (``tp`` int8 [D]:
    1 / 0; ignored detections removed beforehand) against ``n_gt`` GT instances; NaN without
    GT."""
    if n_gt <= 0:
        return float("nan")
    order = np.argsort(-np.asarray(score), kind="stable")
    hit = np.asarray(tp)[order] == 1
    ctp = np.cumsum(hit)
    cfp = np.cumsum(~hit)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1)
    # precision envelope (monotone non-increasing in recall)
    envelope = np.maximum.accumulate(precision[::-1])[::-1] if len(precision) else precision
    grid = np.linspace(0.0, 1.0, 101)
    idx = np.searchsorted(recall, grid, side="left")
    vals = np.where(idx < len(envelope), envelope[np.minimum(idx, len(envelope) - 1)], 0.0)
    return float(vals.mean())


def amota_amotp(counts: np.ndarray) -> tuple[float, float]:
    """AMOTA and AMOTP from tracking counts float64 [len(TRACK_SCORE_GRID), 9] (the fields of
    :data:`COUNT_FIELDS`, summed over windows, taken with the :data:`AMOTA_DIST` gate at each
    score threshold)."""
    c = {k: np.asarray(counts, np.float64)[:, i] for i, k in enumerate(COUNT_FIELDS)}
    n_obj = c["num_objects"][0]
    if n_obj <= 0:
        return float("nan"), float("nan")
    tp = c["num_matches"] + c["num_switches"]
    recall = tp / n_obj
    with np.errstate(invalid="ignore", divide="ignore"):
        motp = np.where(tp > 0, c["dist_sum"] / tp, AMOTA_DIST)
    motar, motps = [], []
    for r in RECALL_TARGETS:
        ok = np.nonzero(recall >= r - 1e-12)[0]
        if not len(ok):
            motar.append(0.0)
            motps.append(AMOTA_DIST)
            continue
        j = ok[-1]  # the highest score threshold that reaches the recall target
        err = c["num_switches"][j] + c["num_false_positives"][j] + c["num_misses"][j]
        rj = recall[j]  # the recall reached there (nuScenes interpolates to reach r exactly)
        motar.append(min(1.0, max(0.0, 1.0 - (err - (1.0 - rj) * n_obj) / (rj * n_obj))))
        motps.append(float(motp[j]))
    return float(np.mean(motar)), float(np.mean(motps))


def detection_records(img: Any, traj: Any, yaw: np.ndarray, params: Any,
                      min_pixels: int) -> dict[str, np.ndarray]:
    """Per detection of the images ``img`` (an ``ImagePerception``): its score and its match
    (int8: 1 TP, 0 FP, -1 ignored) for the 2D and BEV boxes, and the number of visible GT."""
    from t2fpv_bench.perception.camera import to_camera
    from t2fpv_bench.perception.render import silhouettes

    q_ego, q_row = img.pair_ego, img.pair_row
    cam_xy = traj.xy[q_row, q_ego]
    cam_yaw = yaw[q_row, q_ego]
    w, h = params.image_width, params.image_height
    clip = np.array([0, 0, w, h], np.float64)

    def clipped(box: np.ndarray) -> np.ndarray:
        out = box.copy()
        out[:, [0, 2]] = np.clip(out[:, [0, 2]], clip[0], clip[2])
        out[:, [1, 3]] = np.clip(out[:, [1, 3]], clip[1], clip[3])
        return np.nan_to_num(out, nan=0.0)

    d_cam = to_camera(img.det_xy, cam_xy[img.det_pair], cam_yaw[img.det_pair])
    d_sil = silhouettes(d_cam, params, np.full(len(d_cam), params.prior_height))
    d_box = np.where(np.isfinite(img.det_box).all(axis=1)[:, None], img.det_box,
                     clipped(d_sil.extent))
    b_xy = traj.xy[q_row[img.body_pair], img.body_ped]
    b_cam = to_camera(b_xy, cam_xy[img.body_pair], cam_yaw[img.body_pair])
    b_box = np.nan_to_num(img.body_vis_box, nan=0.0)
    r = params.body_radius
    gt_vis = img.body_visible >= min_pixels
    ignore = ~gt_vis & (img.body_visible > 0)
    keep_b = gt_vis | ignore
    m2 = np.zeros(len(d_cam), np.int8)
    mb = np.zeros(len(d_cam), np.int8)
    b_lo = np.searchsorted(img.body_pair, np.arange(len(q_ego) + 1))
    d_lo = np.searchsorted(img.det_pair, np.arange(len(q_ego) + 1))
    for q in np.nonzero(np.diff(d_lo) > 0)[0]:
        ds = slice(d_lo[q], d_lo[q + 1])
        bs = np.arange(b_lo[q], b_lo[q + 1])
        bs = bs[keep_b[bs]]
        sc = img.det_score[ds]
        m2[ds] = match_image(d_box[ds], sc, b_box[bs], ignore[bs])
        sq_d = np.concatenate([d_cam[ds] - r, d_cam[ds] + r], axis=1)
        sq_b = np.concatenate([b_cam[bs] - r, b_cam[bs] + r], axis=1)
        mb[ds] = match_image(sq_d, sc, sq_b, ignore[bs])
    return {"score": img.det_score, "match_2d": m2, "match_bev": mb,
            "num_gt": np.array([int(gt_vis.sum())])}


def summarize_detections(records: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """AP_2D, AP_BEV (in %, as the paper) and the recall at the output threshold of pooled
    :func:`detection_records`."""
    if not records:
        return {"ap_2d": float("nan"), "ap_bev": float("nan"), "recall_2d": float("nan")}
    score = np.concatenate([r["score"] for r in records])
    n_gt = int(sum(int(r["num_gt"][0]) for r in records))
    out = {}
    for key, name in (("match_2d", "ap_2d"), ("match_bev", "ap_bev")):
        m = np.concatenate([r[key] for r in records])
        keep = m >= 0
        out[name] = 100.0 * average_precision(score[keep], m[keep], n_gt)
        if key == "match_2d":
            out["recall_2d"] = float((m == 1).sum() / n_gt) if n_gt else float("nan")
    return out
