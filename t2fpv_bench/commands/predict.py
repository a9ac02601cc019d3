"""`t2fpv-bench predict`: write a predictions file for a plugin combination.

Runs imputer -> [corrector] -> imputer.postprocess -> predictor on every scene of the chosen
folds' split (default: all five folds, test) and writes the K = 20 sampled futures of every agent,
keyed by stable agent ids, to one .npz.  Plugins are constructed with their default
configuration; trainable plugins (torch modules) come from --weights: a weights file (a run's
weights/<fold>.pt, or one written with t2fpv_bench.weights.save_weights) or a directory of
<fold>.pt files, each fold scored with its own fold's weights and the configuration saved with
them (--folds then defaults to the folds the weights cover).  Each fold's split runs with the
same --seed, in chunks of --batch-scenes scenes (chunk i gets a seed derived from the seed and
i); --seed N with a run's weights gives that seed-N run's test predictions.
"""

from __future__ import annotations

import argparse
import json

from t2fpv_bench.commands import add_folds_argument
from t2fpv_bench.constants import K
from t2fpv_bench.raw import SPLITS


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``predict``."""
    p = sub.add_parser(
        "predict",
        help="write K=20 predictions of an imputer/predictor combination (trained ones: "
        "--weights)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--imputer", required=True, help="imputer name or pkg.module:Class")
    p.add_argument("--predictor", required=True, help="predictor name or pkg.module:Class")
    p.add_argument("--corrector", default=None, help="corrector name or pkg.module:Class")
    p.add_argument("--dataset", required=True, metavar="DIR", help="built dataset directory")
    add_folds_argument(p, "all five, or those --weights covers")
    p.add_argument("--split", default="test", choices=SPLITS, help="split to predict (test)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (0)")
    p.add_argument("--batch-scenes", type=int, default=256, help="scenes per chunk (256)")
    p.add_argument("--weights", default=None, metavar="FILE|DIR",
                   help="trained torch plugins: a weights file or a directory of <fold>.pt")
    p.add_argument("--out", required=True, metavar="PRED.npz", help="predictions file to write")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``predict``."""
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.evaluation import predict

    summary = predict(
        Dataset.open(args.dataset), args.imputer, args.predictor, args.corrector, args.folds,
        args.split, args.seed, args.batch_scenes, args.out, progress=True, force=args.force,
        weights=args.weights,
    )
    if args.json:
        print(json.dumps(summary, sort_keys=True, allow_nan=False))
    else:
        per = ", ".join(f"{f} {n}" for f, n in summary["agents"].items())
        print(f"wrote {summary['out']}: {summary['num_agents']} agents x K={K} ({per})")
    return 0
