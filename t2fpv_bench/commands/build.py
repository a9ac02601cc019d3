"""`t2fpv-bench build`: build the frozen FPV dataset from the raw split files."""

from __future__ import annotations

import argparse
import json
import time

from t2fpv_bench.commands import add_build_arguments, add_raw_argument
from t2fpv_bench.dataset.format import LADDER


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``build``."""
    p = sub.add_parser("build", help="build the frozen FPV dataset from the raw ETH/UCY files",
                       description="Build the frozen FPV dataset (all 5 folds x 3 splits).")
    add_raw_argument(p)
    p.add_argument("--out", metavar="DIR", required=True, help="dataset directory to create")
    p.add_argument("--source", choices=LADDER, default="sim",
                   help="perception source: sim (simulated FPV, default) or bev (top-down), "
                   "or a rung of the ablation ladder between them, each adding one error to "
                   "the one before: fov (bev + field of view: GT points where in view), "
                   "occlusion (+ occlusion by other bodies), detector (+ detector noise and "
                   "misses, identity known; sim then adds the tracker)")
    add_build_arguments(p, "worker processes")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out that is a t2fpv-bench dataset directory "
                   "(anything else is refused untouched)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build the dataset and print where it is and its content hash."""
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.dataset.build import build_dataset
    from t2fpv_bench.errors import BenchError
    from t2fpv_bench.raw import resolve_raw_dir

    if args.workers < 1:
        raise BenchError(f"--workers {args.workers}: expected a positive number")
    if args.tracking_windows is not None and args.tracking_windows < 0:
        raise BenchError(f"--tracking-windows {args.tracking_windows}: expected 0 or more")
    raw = resolve_raw_dir(args.raw)
    extra = {} if args.tracking_windows is None else {"tracking_windows": args.tracking_windows}
    t0 = time.perf_counter()
    out = build_dataset(raw, args.out, source=args.source, seed=args.seed, workers=args.workers,
                        progress=True, overwrite=args.force, **extra)
    seconds = time.perf_counter() - t0
    ds = Dataset.open(out)
    if args.json:
        print(json.dumps({"path": str(out), "source": ds.source, "seed": args.seed,
                          "content_hash": ds.content_hash, "seconds": round(seconds, 3)}))
    else:
        print(f"built {ds.source} dataset in {out} ({seconds:.1f} s)")
        print(f"content hash {ds.content_hash}")
    return 0
