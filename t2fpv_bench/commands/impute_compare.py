"""`t2fpv-bench impute-compare`: the paired change in missing-point history error, run A to B.

RUN_A (the baseline, e.g. `impute --imputer linear --out A`) and RUN_B (e.g. `impute --imputer
linear --corrector egofix --out B`) are impute directories of one dataset.  Per fold (default:
every fold both finished) and on average: the mean error of the missing points of the test
detection rows in A and in B, the change B - A (m) and the relative change B / A - 1, each with
a 95 % percentile bootstrap interval that resamples clusters of rows (--interval-unit: 8 s
time blocks by default) and draws the same clusters for both runs; then the same split by the
points' position (before the first, between, after the last observed point).  The runs must
hold the same rows (agent ids and missing points); that is checked.
"""

from __future__ import annotations

import argparse
import json

from t2fpv_bench.commands import add_folds_argument, add_output_arguments


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``impute-compare``."""
    from t2fpv_bench.reports.agents import CLUSTERS, DEFAULT_CLUSTER

    p = sub.add_parser("impute-compare",
                       help="paired change in missing-point history error between two "
                       "impute directories, with clustered bootstrap intervals",
                       description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_a", metavar="RUN_A", help="impute directory of the baseline")
    p.add_argument("run_b", metavar="RUN_B", help="impute directory compared with it")
    add_folds_argument(p, "every fold both finished")
    p.add_argument("--interval-unit", choices=CLUSTERS, default=DEFAULT_CLUSTER,
                   help="what the intervals resample: block (8 s time blocks of test windows; "
                   "default), pedestrian (agent identities) or scene (test scenes)")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``impute-compare``."""
    from t2fpv_bench.reports.impute_compare import compare_imputations, comparison_tables

    result = compare_imputations(args.run_a, args.run_b, args.folds, args.interval_unit)
    if args.json:
        print(json.dumps(result, sort_keys=True, allow_nan=False))
    else:
        print("\n\n".join(t.render(args.format) for t in comparison_tables(result)))
    return 0
