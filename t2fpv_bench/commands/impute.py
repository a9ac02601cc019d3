"""`t2fpv-bench impute`: history error of an imputer [+ corrector] per fold, no predictor.

A trainable imputer (NAOMI) is trained per fold under --profile as in `run`'s imputer stage,
and cached; a trainable corrector is trained on its own loss alone.  The table shows the error
(m) of the final history against the GT history over detection rows: all points, missing
points, and the missing points before the first, between, and after the last detection.

--out DIR keeps every finished fold in DIR (run.json, folds/<fold>.json) with the per-point
errors its numbers average (errors/<fold>.npz: the detection rows' agent ids, point positions,
distances and resampling clusters), for `t2fpv-bench impute-compare`; a fold this
configuration already finished there is kept, not redone, and other folds may be added later.
"""

from __future__ import annotations

import argparse
import json
import sys

from t2fpv_bench.commands import (
    add_folds_argument,
    add_output_arguments,
    add_plugin_option_arguments,
    plugin_options,
)
from t2fpv_bench.training.profiles import PROFILES


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``impute``."""
    p = sub.add_parser("impute", help="history error of an imputer [+ corrector] per fold",
                       description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--imputer", required=True, help="imputer name or pkg.module:Class")
    p.add_argument("--corrector", default=None, help="corrector name or pkg.module:Class")
    add_plugin_option_arguments(p, ("imputer", "corrector"))
    p.add_argument("--dataset", required=True, metavar="DIR", help="built dataset directory")
    add_folds_argument(p, "all five")
    p.add_argument("--profile", choices=tuple(PROFILES), default="paper",
                   help="training budget of trainable plugins (default paper)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="impute directory: keep each fold there with its per-point errors "
                   "(for impute-compare); default: write nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``impute``."""
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.runs.imputation import evaluate_imputation, imputation_table

    result = evaluate_imputation(
        Dataset.open(args.dataset), args.imputer, args.corrector,
        *plugin_options(args, ("imputer", "corrector")).values(), args.folds, args.profile,
        args.seed, args.threads, progress=not args.no_progress, out=args.out)
    if result["kept_folds"]:
        print(f"kept fold {', '.join(result['kept_folds'])} of {args.out} (finished there by "
              "this configuration before)", file=sys.stderr)
    if args.json:
        print(json.dumps(result, sort_keys=True, allow_nan=False, default=str))
    else:
        print(imputation_table(result).render(args.format))
    if args.out is not None:
        print(f"per-point errors: {args.out}/errors/", file=sys.stderr)
    return 0
