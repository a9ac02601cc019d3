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


#: Columns of the card (all sources) and the tracking/Table II columns (``sim`` only).
CARD_COLUMNS = ("num_ego", "num_dets", "dets_per_ego", "det_hist_ade", "fpv_error_rate")
TRACKING_COLUMNS = ("mota", "motp", "idf1", "id_switches", "ap_2d", "ap_bev", "amota", "amotp",
                    "wrong_identity_share", "wrong_source_share")


def card_table(stats: dict, source: str) -> Table:
    """The dataset card per fold and split, the paper's Tables IV and II under each test row."""
    from t2fpv_bench.raw import FOLDS, SPLITS

    cols = list(CARD_COLUMNS) + (list(TRACKING_COLUMNS) if source == "sim" else [])
    table = Table(["fold", "split", *cols], align=["l", "l"] + ["r"] * len(cols))
    for fold in FOLDS:
        for split in SPLITS:
            s = stats.get(fold, {}).get(split, {})
            table.add(fold, split, *[s.get(c) for c in cols])
            if split == "test":
                paper = PAPER_TABLE_IV[fold]
                table.add("", "paper", int(paper["num_ego"]), int(paper["num_dets"]),
                          paper["num_dets"] / paper["num_ego"], paper["det_hist_ade"],
                          paper["fpv_error_rate"],
                          *[PAPER_TABLE_II[fold].get(c, "") for c in cols[len(CARD_COLUMNS):]])
    return table
