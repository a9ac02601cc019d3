"""The dataset card: per-split statistics of paper Table IV, and the paper's test values."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from t2fpv_bench.batch import OBS_LEN
from t2fpv_bench.interp import fill_linear
from t2fpv_bench.tables import Table

#: Paper Table IV (test splits): num_ego, num_dets, det_hist_ade ("Det MSE"), fpv_error_rate.
PAPER_TABLE_IV: dict[str, dict[str, float]] = {
    "eth": {"num_ego": 181, "num_dets": 60, "det_hist_ade": 2.05, "fpv_error_rate": 0.44},
    "hotel": {"num_ego": 1053, "num_dets": 449, "det_hist_ade": 2.03, "fpv_error_rate": 0.51},
    "univ": {"num_ego": 24334, "num_dets": 120072, "det_hist_ade": 1.13, "fpv_error_rate": 0.45},
    "zara1": {"num_ego": 5939, "num_dets": 3686, "det_hist_ade": 0.64, "fpv_error_rate": 0.28},
    "zara2": {"num_ego": 17608, "num_dets": 11775, "det_hist_ade": 1.05, "fpv_error_rate": 0.32},
}


#: Paper Table II (test splits): AP_2D and AP_BEV (%, IoU 0.5, visible GT), AMOTA, AMOTP (m).
PAPER_TABLE_II: dict[str, dict[str, float]] = {
    "eth": {"ap_2d": 96.50, "ap_bev": 44.10, "amota": 0.384, "amotp": 1.262},
    "hotel": {"ap_2d": 94.24, "ap_bev": 42.56, "amota": 0.361, "amotp": 1.325},
    "univ": {"ap_2d": 90.65, "ap_bev": 67.56, "amota": 0.318, "amotp": 1.465},
    "zara1": {"ap_2d": 97.29, "ap_bev": 90.22, "amota": 0.709, "amotp": 0.610},
    "zara2": {"ap_2d": 94.67, "ap_bev": 73.78, "amota": 0.517, "amotp": 1.000},
}


def split_card(arrays: Mapping[str, np.ndarray]) -> dict[str, float | int | None]:
    """Return num_ego, num_dets, dets_per_ego, det_hist_ade and fpv_error_rate of one split.

    ``det_hist_ade``: mean over detection rows of the mean Euclidean distance between the linearly
    filled history and the GT history; ``fpv_error_rate``: sum(1 - valid) / (8 x num_dets).
    """
    is_ego = np.asarray(arrays["is_ego"], dtype=bool)
    det = ~is_ego
    num_ego = int(is_ego.sum())
    num_dets = int(det.sum())
    if num_dets:
        valid = np.asarray(arrays["valid"])[det]
        filled = fill_linear(np.asarray(arrays["obs"], np.float64)[det], valid)
        err = np.linalg.norm(filled - np.asarray(arrays["gt_hist"], np.float64)[det], axis=-1)
        ade: float | None = float(err.mean(axis=1).mean())
        fpv: float | None = float((~valid).sum() / (OBS_LEN * num_dets))
    else:
        ade = fpv = None
    return {
        "num_ego": num_ego,
        "num_dets": num_dets,
        "dets_per_ego": float(num_dets / num_ego) if num_ego else None,
        "det_hist_ade": ade,
        "fpv_error_rate": fpv,
    }


#: The card's columns (every source) and the tracking / Table II columns (``sim`` only), as
#: (stats key, column header).
CARD_COLUMNS = (("num_ego", "egos"), ("num_dets", "dets"), ("dets_per_ego", "dets/ego"),
                ("det_hist_ade", "det ADE (m)"), ("fpv_error_rate", "FPV rate"))
TRACKING_COLUMNS = (("mota", "MOTA"), ("motp", "MOTP (m)"), ("idf1", "IDF1"),
                    ("id_switches", "ID sw"), ("ap_2d", "AP_2D"), ("ap_bev", "AP_BEV"),
                    ("amota", "AMOTA"), ("amotp", "AMOTP (m)"),
                    ("wrong_identity_share", "wrong id"), ("wrong_source_share", "wrong src"))


def card_tables(stats: dict, source: str, tracking: dict | None = None) -> list[Table]:
    """The dataset card per fold and split, the paper's Table IV under each test row; for
    ``sim`` also the tracking and detection quality, the paper's Table II under each test row.
    ``tracking`` is the manifest's ``params.tracking_eval`` (for the notes)."""
    from t2fpv_bench.raw import FOLDS, SPLITS

    card = Table(["fold", "split", *(h for _, h in CARD_COLUMNS)],
                 title="dataset card (paper Table IV; 'paper' rows: the paper's test splits)",
                 notes=["det ADE: mean distance between the linearly filled detection history "
                        "and the GT history;", "FPV rate: share of missing detection history "
                        "points"],
                 align=["l", "l"] + ["r"] * len(CARD_COLUMNS))
    tr = tracking or {}
    quality = Table(
        ["fold", "split", *(h for _, h in TRACKING_COLUMNS)],
        title=f"tracking and detection quality (paper Table II), on <= "
        f"{tr.get('windows_per_split', '?')} evenly spaced windows per split",
        notes=[f"MOTA, MOTP, IDF1, ID sw: the tracker against the visible GT (match within "
               f"{tr.get('max_dist', '?')} m);",
               f"AP_2D, AP_BEV: %, IoU {tr.get('ap_iou', '?')}, visible GT; AMOTA, AMOTP: "
               f"nuScenes, {tr.get('amota_dist', '?')} m gate;",
               "wrong id: share of detection rows mostly nearer another pedestrian's GT;",
               "wrong src: share of rows whose track is mostly not the matched pedestrian's "
               "own detections"],
        align=["l", "l"] + ["r"] * len(TRACKING_COLUMNS))
    for fold in FOLDS:
        for split in SPLITS:
            s = stats.get(fold, {}).get(split, {})
            card.add(fold, split, *[s.get(k) for k, _ in CARD_COLUMNS])
            quality.add(fold, split, *[s.get(k) for k, _ in TRACKING_COLUMNS])
            if split == "test":
                iv, ii = PAPER_TABLE_IV[fold], PAPER_TABLE_II[fold]
                card.add("", "paper", int(iv["num_ego"]), int(iv["num_dets"]),
                         iv["num_dets"] / iv["num_ego"], iv["det_hist_ade"],
                         iv["fpv_error_rate"])
                quality.add("", "paper", *[ii.get(k, "") for k, _ in TRACKING_COLUMNS])
    return [card, quality] if source == "sim" else [card]
