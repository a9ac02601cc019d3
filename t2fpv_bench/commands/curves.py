"""`t2fpv-bench curves`: plot the learning curves of run directories into a PNG.

Per fold that trained at least one epoch (finished folds from folds/<fold>.json, folds still
training from their checkpoint): the train loss, the validation score the run selects by, and
the learning rate, against optimiser steps, one line per run and fold.  Prints a table of the
curves (last epoch, steps, best epoch, lowest validation score, test minADE); with --reference
RUN (e.g. a `paper` run), every other run's share of its optimiser steps and test minADE
relative to it, and whether that meets the budget rule (at most 25 % of the steps, at most 3 %
above the test minADE).
"""

from __future__ import annotations

import argparse
import json

from t2fpv_bench.commands import add_output_arguments


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``curves``."""
    p = sub.add_parser(
        "curves",
        help="plot the learning curves of run directories (PNG)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", nargs="+", metavar="RUN_DIR",
                   help="run directories, or runs' result records (e.g. in submissions/)")
    p.add_argument("--out", required=True, metavar="PNG", help="the figure to write")
    p.add_argument("--title", default="learning curves", help="the figure's title")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--reference", metavar="RUN_DIR",
                   help="compare the other runs with this one (one of RUN_DIR, e.g. the "
                   "paper run): steps share, test minADE relative to it, the budget rule")
    add_output_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handle ``curves``."""
    from pathlib import Path

    from t2fpv_bench.atomic import check_output_file, write_bytes_atomic
    from t2fpv_bench.runs.curves import collect_curves, curves_png, curves_table

    out = check_output_file(args.out, "figure", args.force)
    curves = collect_curves(args.runs)
    reference = None
    if args.reference is not None:  # a directory's name, or a record's run name
        ref = Path(args.reference)
        reference = collect_curves([ref])[0]["run"] if ref.is_file() else ref.name
    table = curves_table(curves, reference)  # a bad --reference fails before writing
    write_bytes_atomic(out, curves_png(curves, args.title))
    if args.json:
        print(json.dumps({"figure": str(out), "curves": curves, "table": table.to_dict()},
                         sort_keys=True, allow_nan=False))
    else:
        print(table.render(args.format))
    return 0
