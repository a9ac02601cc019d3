"""`t2fpv-bench impute`: history error of an imputer [+ corrector] per fold, no predictor.

A trainable imputer (NAOMI) is trained per fold under --profile as in `run`'s imputer stage,
and cached; a trainable corrector is trained on its own loss alone.  The table shows the error
(m) of the final history against the GT history over detection rows: all points, missing
points, and the missing points before the first, between, and after the last detection.
"""

from __future__ import annotations

import argparse
import json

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
        args.seed, args.threads, progress=not args.no_progress)
    if args.json:
        print(json.dumps(result, sort_keys=True, allow_nan=False, default=str))
    else:
        print(imputation_table(result).render(args.format))
    return 0
