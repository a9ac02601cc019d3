"""`t2fpv-bench stats`: the dataset card (paper Table IV per fold and split)."""

from __future__ import annotations

import argparse
import json

from t2fpv_bench.commands import add_output_arguments


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``stats``."""
    p = sub.add_parser("stats", help="show a dataset's card (Table IV statistics per split)")
    p.add_argument("dir", metavar="DIR", help="dataset directory")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the card of a verified dataset."""
    from t2fpv_bench.card.split_card import card_table
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.raw import FOLDS, SPLITS

    ds = Dataset.open(args.dir)
    stats = ds.stats
    if args.json:
        folds = {f: {s: stats.get(f, {}).get(s, {}) for s in SPLITS} for f in FOLDS}
        out = {"source": ds.source, "content_hash": ds.content_hash, "folds": folds}
        kalman = ds.manifest.get("params", {}).get("kalman_noise")
        if kalman:
            out["kalman_noise"] = kalman
        print(json.dumps(out))
        return 0
    if args.format != "text":
        print(card_table(stats, ds.source).render(args.format))
        return 0
    print(f"dataset {args.dir}  source {ds.source}  content hash {ds.content_hash}")
    print("det_hist_ade: mean distance (m) between the linearly filled detection history and "
          "the GT history; fpv_error_rate: share of missing detection history points")
    if ds.source == "sim":
        tr = ds.manifest.get("params", {}).get("tracking_eval", {})
        print(f"tracking (MOTA, MOTP in m, IDF1, ID switches): tracker vs visible GT over "
              f"<= {tr.get('windows_per_split', '?')} evenly spaced windows per split, match "
              f"distance {tr.get('max_dist', '?')} m")
        if "ap_iou" in tr:
            print(f"Table II on the same windows: AP_2D / AP_BEV (%, IoU {tr['ap_iou']}, "
                  f"visible GT), AMOTA / AMOTP (m, nuScenes, {tr['amota_dist']} m gate); "
                  "wrong_identity_share: detection rows whose points are mostly nearer another "
                  "pedestrian's GT; wrong_source_share: rows whose track is mostly not the "
                  "matched pedestrian's own detections")
        kal = ds.manifest.get("params", {}).get("kalman_noise")
        if kal:
            from t2fpv_bench.card.kalman_fit import describe_noise

            print("tracker Kalman noise estimated per fold from its train split: " + "; ".join(
                f"{fold} {describe_noise(f)}" for fold, f in kal["folds"].items()))
    print(card_table(stats, ds.source).text())
    return 0
