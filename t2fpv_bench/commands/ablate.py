"""`t2fpv-bench ablate`: the ablation ladder, where FPV prediction error comes from.

Builds one dataset per rung into DIR/<rung>/ (bev; fov: + field of view; occlusion: + occlusion
by other bodies; detector: + detector noise and misses, identity known; sim: + tracking), each
adding one perception error to the rung before, reusing a rung dataset already in DIR when it
was built from the same raw data with the same seed and parameters.  Then it scores one
non-learned imputer + predictor (default linear + cv, the constant-velocity predictor of the
example plugin package) on every chosen fold's test split of every rung and writes
DIR/ablation.json, DIR/ablation.md and the figure DIR/ablation.png.  Every rung is an ordinary
dataset (verify, stats, predict and evaluate work on it); --folds only selects what is scored.
A full ladder is about four full builds (the bev rung needs no rendering).
"""

from __future__ import annotations

import argparse
import json

from t2fpv_bench.commands import (
    add_build_arguments,
    add_folds_argument,
    add_output_arguments,
    add_raw_argument,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``ablate``."""
    p = sub.add_parser(
        "ablate",
        help="build the ablation ladder (bev .. sim, one error at a time) and score it",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", metavar="DIR", required=True,
                   help="directory of the rung datasets and the results (created if needed)")
    add_raw_argument(p)
    add_folds_argument(p, "all five")
    add_build_arguments(p, "build worker processes")
    p.add_argument("--imputer", default="linear", help="imputer name (default linear)")
    p.add_argument("--predictor", default="cv", help="predictor name (default cv)")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``ablate``."""
    from t2fpv_bench.grid.ablation import ablate, ablation_table
    from t2fpv_bench.jsonio import dumps
    from t2fpv_bench.raw import resolve_raw_dir

    raw = resolve_raw_dir(args.raw)
    extra = {} if args.tracking_windows is None else {"tracking_windows": args.tracking_windows}
    result = ablate(raw, args.out, folds=args.folds, seed=args.seed, workers=args.workers,
                    imputer=args.imputer, predictor=args.predictor, progress=True, **extra)
    if args.json:
        print(json.dumps(json.loads(dumps(result)), sort_keys=True, allow_nan=False))
    else:
        print(ablation_table(result).render(args.format))
    return 0
