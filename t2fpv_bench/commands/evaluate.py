"""`t2fpv-bench evaluate`: score a predictions file against a dataset split.

The fold of every prediction row is read off its raw_file id (<fold>/<split>/<file>), so one
file may hold several folds.  Without --fold every fold present in the file is scored and every
row must match an agent of its fold's split; with --fold only those folds are scored and rows of
other folds are ignored (and counted).  Each scored split must be complete: one prediction per
agent, K = 20 samples.  The harness takes the minimum over K.
"""

from __future__ import annotations

import argparse
import json
import sys

from t2fpv_bench.commands import add_folds_argument, add_output_arguments
from t2fpv_bench.raw import SPLITS


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``evaluate``."""
    p = sub.add_parser(
        "evaluate",
        help="score a predictions file (minADE/minFDE, K=20) against a dataset split",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("predictions", metavar="PRED", help="predictions .npz file")
    p.add_argument("--dataset", required=True, metavar="DIR", help="built dataset directory")
    add_folds_argument(p, "the folds present in the file")
    p.add_argument("--split", default="test", choices=SPLITS, help="split to score (test)")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``evaluate``."""
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.evaluation import evaluate, evaluation_table

    result = evaluate(args.predictions, Dataset.open(args.dataset), args.folds, args.split)
    if args.json:
        print(json.dumps(result, sort_keys=True, allow_nan=False))
    else:
        print("\n\n".join(t.render(args.format) for t in evaluation_table(result)))
        if result["ignored_rows"]:
            print(
                f"note: ignored {result['ignored_rows']} prediction rows of other folds",
                file=sys.stderr,
            )
    return 0
