"""`t2fpv-bench stats`: the dataset card (paper Table IV per fold and split)."""

from __future__ import annotations

import argparse
import json
from typing import Any

_COLUMNS = ("num_ego", "num_dets", "dets_per_ego", "det_hist_ade", "fpv_error_rate")
_TRACKING = ("mota", "motp", "idf1", "id_switches", "ap_2d", "ap_bev", "amota", "amotp",
             "wrong_identity_share")


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``stats``."""
    p = sub.add_parser("stats", help="show a dataset's card (Table IV statistics per split)")
    p.add_argument("dir", metavar="DIR", help="dataset directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return f"{value:,}" if isinstance(value, int) else str(value)


def card_table(stats: dict[str, Any], source: str) -> str:
    """Return the human-readable card: our values per fold/split, paper Table IV beside test."""
    from t2fpv_bench.dataset.card import PAPER_TABLE_II, PAPER_TABLE_IV
    from t2fpv_bench.raw import FOLDS, SPLITS

    cols = list(_COLUMNS) + (list(_TRACKING) if source == "sim" else [])
    head = ["fold", "split", *cols]
    rows = []
    for fold in FOLDS:
        for split in SPLITS:
            s = stats.get(fold, {}).get(split, {})
            rows.append([fold, split, *[_fmt(s.get(c)) for c in cols]])
            if split == "test":
                paper = PAPER_TABLE_IV[fold]
                dpe = paper["num_dets"] / paper["num_ego"]
                rows.append(["", "paper", _fmt(int(paper["num_ego"])),
                             _fmt(int(paper["num_dets"])), _fmt(dpe),
                             _fmt(paper["det_hist_ade"]), _fmt(paper["fpv_error_rate"]),
                             *[_fmt(PAPER_TABLE_II[fold][c]) if c in PAPER_TABLE_II[fold]
                               else "" for c in cols[len(_COLUMNS):]]])
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(h.rjust(w) if i > 1 else h.ljust(w)
                       for i, (h, w) in enumerate(zip(head, widths, strict=True)))]
    lines.append("  ".join("-" * w for w in widths))
    for r in rows:
        lines.append("  ".join(c.rjust(w) if i > 1 else c.ljust(w)
                               for i, (c, w) in enumerate(zip(r, widths, strict=True))))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the card of a verified dataset."""
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.raw import FOLDS, SPLITS

    ds = Dataset.open(args.dir)
    stats = ds.stats
    if args.json:
        folds = {f: {s: stats.get(f, {}).get(s, {}) for s in SPLITS} for f in FOLDS}
        print(json.dumps({"source": ds.source, "content_hash": ds.content_hash,
                          "folds": folds}))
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
                  "wrong_identity_share: detection rows following another pedestrian")
    print(card_table(stats, ds.source))
    return 0
