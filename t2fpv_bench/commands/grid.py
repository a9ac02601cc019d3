"""`t2fpv-bench grid`: every imputer x predictor x corrector setting x seed as a run, in
parallel."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from t2fpv_bench.commands import (
    add_folds_argument,
    add_output_arguments,
    add_plugin_option_arguments,
    plugin_options,
)
from t2fpv_bench.training.profiles import PROFILES

#: The choices of ``--cofe`` and ``--executor``: the keys of
#: :data:`t2fpv_bench.grid.plan.COFE_SETTINGS` and :data:`t2fpv_bench.grid.executors.EXECUTORS`,
#: spelled out so that registering the command (every ``t2fpv-bench`` call, ``--help``
#: included) does not import the grid and, through it, torch (tests/test_cli.py pins both).
COFE_CHOICES = ("off", "on", "both")
EXECUTOR_CHOICES = ("local", "ray")


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of names, got "
                                         f"{text!r}")
    return names


def _seeds(text: str) -> list[int]:
    try:
        return [int(s) for s in _names(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got "
                                         f"{text!r}") from None


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``grid``."""
    p = sub.add_parser(
        "grid",
        help="run every imputer x predictor x CoFE x seed combination (the paper's Table III)",
        description="Run a grid of benchmark runs: every imputer x predictor x corrector x "
        "seed is one run directory under --out (named as `t2fpv-bench run` names it), every "
        "(run, fold) one task on a local process pool or a Ray cluster.  The dataset is opened "
        "once and a trainable imputer (NAOMI) is trained once per fold and seed.  Running the "
        "same command again skips the finished folds.  Prints every run's fold-average "
        "minADE/minFDE; exits non-zero when a task failed.",
    )
    p.add_argument("--imputers", type=_names, required=True, metavar="NAMES",
                   help="comma-separated imputer names or pkg.module:Class (e.g. "
                   "linear,smooth,naomi)")
    p.add_argument("--predictors", type=_names, required=True, metavar="NAMES",
                   help="comma-separated predictor names (e.g. vrnn,avrnn,sgnet)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--cofe", choices=COFE_CHOICES, default="both",
                       help="runs without CoFE (off), with it (on) or both (default both)")
    which.add_argument("--correctors", type=_names, default=None, metavar="NAMES",
                       help="comma-separated corrector settings instead of --cofe, 'none' for "
                       "no corrector (e.g. none,cofe,egofix)")
    p.add_argument("--cofe-mode", choices=("faithful", "e2e"), default=None,
                   help="CoFE training mode (default: CoFE's own, faithful)")
    # the corrector's options (CoFE's, e.g. stage=separate, or the one corrector of --correctors)
    add_plugin_option_arguments(p, ("corrector",))
    p.add_argument("--profile", choices=tuple(PROFILES), default="paper",
                   help="training budget (default paper = reference hyperparameters)")
    p.add_argument("--seeds", type=_seeds, default=[1], metavar="N,N",
                   help="comma-separated seeds (default 1)")
    add_folds_argument(p, "all five")
    p.add_argument("--executor", choices=EXECUTOR_CHOICES, default="local",
                   help="local: a process pool on this machine (default); ray: a Ray cluster")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (default: start a local Ray instance)")
    p.add_argument("--workers", "--jobs", dest="jobs", type=int, default=None,
                   help="tasks at once (default: CPUs / --threads; with Ray the cluster's); "
                   "each task uses --threads torch threads")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads per task (default 1; recorded, numbers depend on it)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                   help="where each task trains and tests (default cpu)")
    p.add_argument("--gpus-per-task", type=float, default=None,
                   help="GPUs a Ray task asks for (default 1 with --device cuda, else 0)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--dataset", type=Path, default=None, help="built dataset directory")
    src.add_argument("--raw", type=Path, default=None,
                     help="raw ETH/UCY data to build the default sim dataset from "
                     "(default $T2FPV_BENCH_RAW); the build is cached")
    p.add_argument("--out", type=Path, default=Path("runs"),
                   help="directory of the run directories (default runs, as `t2fpv-bench run`)")
    p.add_argument("--dry-run", action="store_true",
                   help="run nothing: print per cell the folds finished, those still to run and "
                   "their estimated time (--no-estimate: without timing any step)")
    p.add_argument("--no-estimate", action="store_true",
                   help="with --dry-run: skip the estimate (it times a few training steps of "
                   "each method)")
    p.add_argument("--no-progress", action="store_true", help="no status line")
    add_output_arguments(p, json_help='print only the grid summary (JSON)')
    p.set_defaults(func=handle)


def _corrector_options(args: argparse.Namespace
                       ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``--corrector-opt`` as (CoFE's options, the other correctors' options by name): they
    belong to CoFE under ``--cofe``, to the one corrector named in ``--correctors``."""
    from t2fpv_bench.grid import GridError
    from t2fpv_bench.grid.plan import NO_CORRECTOR

    opts = plugin_options(args, ("corrector",))["corrector"]
    if args.correctors is None or not opts:
        return opts, {}
    named = [c for c in dict.fromkeys(args.correctors) if c != NO_CORRECTOR]
    if len(named) != 1:
        raise GridError(f"--corrector-opt with {len(named)} correctors in --correctors "
                        f"({', '.join(named) or 'none'}): expected exactly one (run one grid "
                        "per corrector's options; the grids can share --out)")
    return (opts, {}) if named[0] == "cofe" else ({}, {named[0]: opts})


def handle(args: argparse.Namespace) -> int:
    """Run the grid, print the summary; 1 when any task failed."""
    from t2fpv_bench.grid import GridError, GridSpec, run_grid_spec
    from t2fpv_bench.grid.summary import summary_table
    from t2fpv_bench.raw import FOLDS
    from t2fpv_bench.runs import RunError

    if args.threads < 1:
        raise RunError("--threads must be at least 1")
    cofe_options, other_options = _corrector_options(args)
    spec = GridSpec(imputers=args.imputers, predictors=args.predictors, cofe=args.cofe,
                    correctors=args.correctors, cofe_mode=args.cofe_mode,
                    cofe_options=cofe_options, corrector_options=other_options,
                    profile=args.profile, seeds=args.seeds,
                    folds=args.folds or FOLDS, dataset=args.dataset, raw=args.raw,
                    out=args.out, threads=args.threads, device=args.device)
    if args.dry_run:
        from t2fpv_bench.grid import preview_grid
        from t2fpv_bench.grid.summary import preview_table

        preview = preview_grid(spec, jobs=args.jobs, estimate=not args.no_estimate,
                               progress=not args.no_progress)
        print(json.dumps(preview, indent=2, allow_nan=False) if args.json
              else preview_table(preview).render(args.format))
        return 0
    if args.no_estimate:
        raise GridError("--no-estimate goes with --dry-run (a grid that runs prints its "
                        "estimate on the status stream only)")
    summary = run_grid_spec(spec, executor=args.executor, jobs=args.jobs, address=args.address,
                            gpus_per_task=args.gpus_per_task, progress=not args.no_progress)
    if args.json:
        print(json.dumps(summary, indent=2, allow_nan=False))
    else:
        print(summary_table(summary).render(args.format))
    for failure in summary["failures"]:
        print(f"t2fpv-bench: failed: {failure['task']}: {failure['error']}", file=sys.stderr)
    return 1 if summary["failures"] else 0
