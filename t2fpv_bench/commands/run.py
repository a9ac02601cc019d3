"""`t2fpv-bench run`: train and test one imputer [+ corrector] + predictor over the folds."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from t2fpv_bench.commands import (
    add_folds_argument,
    add_output_arguments,
    add_plugin_option_arguments,
    plugin_options,
)
from t2fpv_bench.training.profiles import PROFILES


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``run``."""
    p = sub.add_parser(
        "run",
        help="train + test an imputer [+ CoFE] + predictor over the leave-one-out folds",
        description="Train and test one (imputer, corrector, predictor) combination over the "
        "leave-one-out folds under a training profile and seed.  Writes result.json, the test "
        "predictions, per-epoch checkpoints and the tested weights (weights/<fold>.pt) into "
        "the run directory; running the same command again resumes an interrupted run.  "
        "--weights tests given weights instead of training (--eval-only: test untrained).",
    )
    p.add_argument("--imputer", required=True, help="imputer name or pkg.module:Class")
    p.add_argument("--predictor", required=True, help="predictor name or pkg.module:Class")
    p.add_argument("--corrector", default=None, help="corrector name or pkg.module:Class")
    p.add_argument("--cofe", action="store_true", help="use the CoFE corrector")
    p.add_argument("--cofe-mode", choices=("faithful", "e2e"), default=None,
                   help="CoFE training: faithful (reference: predictor gradient does not reach "
                   "CoFE; default) or e2e (true end-to-end); same as --corrector-opt mode=...")
    add_plugin_option_arguments(p, ("imputer", "corrector", "predictor"))
    p.add_argument("--profile", choices=tuple(PROFILES), default="paper",
                   help="training budget (default paper = reference hyperparameters)")
    add_folds_argument(p, "all five")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1, as reference)")
    p.add_argument("--lr", type=float, default=None,
                   help="learning rate (default: the predictor's declared reference lr)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                   help="where to train and test torch plugins (default cpu; recorded)")
    p.add_argument("--weights", type=Path, default=None, metavar="FILE|DIR",
                   help="test trained torch plugins without training them: a weights file or "
                   "a directory of <fold>.pt (a run's weights/); implies --eval-only, and "
                   "--folds defaults to the folds it covers")
    p.add_argument("--eval-only", action="store_true",
                   help="train nothing: test the plugins as built (or as --weights gives them)")
    p.add_argument("--dataset", type=Path, default=None, help="built dataset directory")
    p.add_argument("--raw", type=Path, default=None,
                   help="raw ETH/UCY data to build the default sim dataset from "
                   "(default $T2FPV_BENCH_RAW); the build is cached")
    p.add_argument("--out", type=Path, default=None,
                   help="run directory (default runs/<imputer>-<corrector|none>-<predictor>-"
                   "<profile>-seed<N>)")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes for building the dataset (default 1)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1; recorded, numbers depend on it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_output_arguments(p, json_help='print only the result record (JSON)')
    p.set_defaults(func=handle)


def config_from_args(args: argparse.Namespace) -> object:
    """The :class:`~t2fpv_bench.runs.RunConfig` the arguments describe."""
    from t2fpv_bench.errors import BenchError
    from t2fpv_bench.raw import FOLDS
    from t2fpv_bench.runs import RunConfig

    corrector = args.corrector
    if args.cofe:
        if corrector not in (None, "cofe"):
            raise BenchError(f"--cofe and --corrector {corrector} contradict each other")
        corrector = "cofe"
    options = plugin_options(args, ("imputer", "corrector", "predictor"))
    if args.cofe_mode is not None:
        if corrector != "cofe":
            raise BenchError("--cofe-mode needs --cofe")
        if options["corrector"].get("mode", args.cofe_mode) != args.cofe_mode:
            raise BenchError("--cofe-mode and --corrector-opt mode=... contradict each other")
        options["corrector"]["mode"] = args.cofe_mode
    return RunConfig(
        imputer=args.imputer, predictor=args.predictor, corrector=corrector,
        imputer_options=options["imputer"], corrector_options=options["corrector"],
        predictor_options=options["predictor"], profile=args.profile,
        folds=args.folds or _weights_folds(args.weights) or FOLDS, seed=args.seed,
        dataset=args.dataset, raw=args.raw, out=args.out, workers=args.workers,
        threads=args.threads, lr=args.lr, device=args.device, progress=not args.no_progress,
        weights=args.weights, eval_only=args.eval_only,
    )


def _weights_folds(weights: Path | None) -> list[str] | None:
    """The folds a --weights file or directory covers (None without one)."""
    if weights is None:
        return None
    from t2fpv_bench.weights import weights_by_fold

    return list(weights_by_fold(weights, None))


def handle(args: argparse.Namespace) -> int:
    """Run the benchmark and print the per-fold table (or the JSON record)."""
    from t2fpv_bench.runs import record_table, run

    config = config_from_args(args)
    record = run(config)
    if args.json:
        print(json.dumps(record, indent=2, allow_nan=False))
        return 0
    table = record_table(record)
    if args.format == "text":
        print(f"run {record['run']} ({record['profile']['name']} profile, seed "
              f"{record['seed']}, dataset {record['dataset']['content_hash'][:12]})")
    print(table.render(args.format))
    out = config.out if config.out is not None else Path("runs") / record["run"]
    print(f"record: {Path(out) / 'result.json'}", file=sys.stderr)
    return 0
