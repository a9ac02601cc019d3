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
    from t2fpv_bench.card.split_card import card_tables
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.raw import FOLDS, SPLITS

    ds = Dataset.open(args.dir)
    stats = ds.stats
    params = ds.manifest.get("params", {})
    kalman = params.get("kalman_noise")
    if args.json:
        folds = {f: {s: stats.get(f, {}).get(s, {}) for s in SPLITS} for f in FOLDS}
        out = {"source": ds.source, "content_hash": ds.content_hash, "folds": folds}
        if kalman:
            out["kalman_noise"] = kalman
        print(json.dumps(out))
        return 0
    tables = card_tables(stats, ds.source, params.get("tracking_eval"))
    if args.format != "text":
        print("\n\n".join(t.render(args.format) for t in tables))
        return 0
    print(f"dataset {args.dir}: source {ds.source}")
    print(f"content hash {ds.content_hash}")
    for table in tables:
        print()
        print(table.text())
    if kalman:
        from t2fpv_bench.card.kalman_fit import describe_noise

        print()
        print("tracker Kalman noise, estimated per fold from its train split:")
        for fold, record in kalman["folds"].items():
            print(f"  {fold:<6} {describe_noise(record)}")
    return 0
