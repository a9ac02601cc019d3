"""EgoFix variants scored on the VALIDATION split only (docs/egofix.md, "Version 2: ablation").

Trains EgoFix on the linear fill of each fold's train split with the harness's own stage
(:func:`t2fpv_bench.runs.stages.train_corrector_alone`, the one `t2fpv-bench impute` uses, with
its model selection on the val split) under a profile, then prints the missing-point history
error of the val split's detection rows, linear fill against EgoFix.  The test split is never
read.  One line per fold and a summary line; with --log, one JSON line per variant appended.

    python docs/egofix/val_ablation.py --tag v2 --dataset DIR [--folds hotel,zara1,zara2]
        [--profile fast] [--seed 1] [--opt inputs=track+ego+geometry mirror=false] [--log F]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from t2fpv_bench.arrays import to_numpy
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.imputers.linear import LinearImputer
from t2fpv_bench.metrics import detection_history_error
from t2fpv_bench.pipeline import impute_history
from t2fpv_bench.registry import load_plugin
from t2fpv_bench.runs.stages import train_corrector_alone, validation_batch
from t2fpv_bench.training.checkpoint import configure_torch, seed_everything
from t2fpv_bench.training.profiles import get_profile


def option(text: str) -> tuple[str, object]:
    key, value = text.split("=", 1)
    parsed: object = {"true": True, "false": False}.get(value, value)
    return key, int(value) if value.isdigit() else parsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tag", required=True)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--folds", default="hotel,zara1,zara2")
    ap.add_argument("--profile", default="fast")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--opt", nargs="*", default=[], help="EgoFix options KEY=VALUE")
    ap.add_argument("--log", default=None, help="append the results as one JSON line")
    a = ap.parse_args()
    opts = dict(option(o) for o in a.opt)
    configure_torch(1)
    ds = Dataset.open(a.dataset)
    profile = get_profile(a.profile)
    res = {}
    for fold in a.folds.split(","):
        seed_everything(a.seed)
        imputer = LinearImputer()
        corrector = load_plugin("corrector", "egofix")(**opts)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            stage = train_corrector_alone(ds, fold, profile, a.seed, imputer, corrector,
                                          Path(tmp) / "checkpoint.pt", "val-ablation", False)
            train_s = time.perf_counter() - t0
        val = validation_batch(ds, fold, profile, a.seed)
        errors = [detection_history_error(to_numpy(impute_history(val.inference(), imputer, c)),
                                          val.gt_hist, val.valid, val.is_ego)["missing"]
                  for c in (None, corrector)]
        res[fold] = {"linear": errors[0], "egofix": errors[1], "rel": errors[1] / errors[0] - 1,
                     "best_epoch": stage["best_epoch"], "train_s": train_s}
        print(f"{a.tag} {fold}: val missing {errors[0]:.4f} -> {errors[1]:.4f} "
              f"({100 * res[fold]['rel']:+.2f} %), best epoch {stage['best_epoch']}, "
              f"train {train_s:.0f} s", flush=True)
    mean = float(np.mean([r["rel"] for r in res.values()]))
    print(f"{a.tag}: " + " ".join(f"{f} {100 * r['rel']:+.2f}" for f, r in res.items())
          + f" | mean {100 * mean:+.2f} %")
    if a.log:
        with open(a.log, "a") as fh:
            fh.write(json.dumps({"tag": a.tag, "profile": a.profile, "opts": opts,
                                 "seed": a.seed, "res": res}) + "\n")


if __name__ == "__main__":
    main()
