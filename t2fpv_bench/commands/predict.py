"""`t2fpv-bench predict`: write a predictions file for a non-learned plugin combination.

Runs imputer -> [corrector] -> imputer.postprocess -> predictor on every scene of the chosen
folds' split (default: all five folds, test) and writes the K = 20 sampled futures of every agent,
keyed by stable agent ids, to one ``.npz`` (see ``t2fpv_bench.predictions``).  Plugins are
constructed with their default configuration; trainable plugins (torch modules) need trained
weights and are run with ``t2fpv-bench run`` instead.  Each fold's split runs with the same
``--seed``, in chunks of ``--batch-scenes`` scenes (chunk ``i`` gets a seed derived from the
seed and ``i``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench import __version__
from t2fpv_bench.batch import PRED_LEN
from t2fpv_bench.errors import PluginError
from t2fpv_bench.metrics import K
from t2fpv_bench.raw import FOLDS, SPLITS

#: ``format`` field of the metadata this command writes.
PREDICTIONS_FORMAT = "t2fpv-bench-predictions"


def register(sub: argparse._SubParsersAction) -> None:
    """Register ``predict``."""
    p = sub.add_parser(
        "predict",
        help="write K=20 predictions of a non-learned imputer/predictor combination",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--imputer", required=True, help="imputer name or pkg.module:Class")
    p.add_argument("--predictor", required=True, help="predictor name or pkg.module:Class")
    p.add_argument("--corrector", default=None, help="corrector name or pkg.module:Class")
    p.add_argument("--dataset", required=True, metavar="DIR", help="built dataset directory")
    p.add_argument(
        "--fold", action="append", choices=FOLDS, metavar="FOLD",
        help=f"fold (repeatable; one of {', '.join(FOLDS)}); default: all five",
    )
    p.add_argument("--split", default="test", choices=SPLITS, help="split to predict (test)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (0)")
    p.add_argument("--batch-scenes", type=int, default=256, help="scenes per chunk (256)")
    p.add_argument("--out", required=True, metavar="PRED.npz", help="predictions file to write")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def instantiate(kind: str, name: str) -> tuple[Any, dict[str, Any]]:
    """Load a plugin through the registry, construct it with defaults; return it and its
    description (registry description plus ``config``)."""
    from t2fpv_bench.registry import describe_plugin, load_plugin

    cls = load_plugin(kind, name)
    torch = sys.modules.get("torch")  # a torch plugin's module has imported torch already
    if torch is not None and issubclass(cls, torch.nn.Module):
        raise PluginError(
            f"{kind} {name!r} is trainable (a torch module) and needs trained weights; "
            "use `t2fpv-bench run` for learned combinations"
        )
    try:
        obj = cls()
    except Exception as exc:
        raise PluginError(
            f"{kind} {name!r} cannot be constructed with its defaults: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    info = describe_plugin(cls)
    info["config"] = obj.get_config()
    return obj, info


def predict(
    dataset: Any,
    imputer: str,
    predictor: str,
    corrector: str | None = None,
    folds: list[str] | None = None,
    split: str = "test",
    seed: int = 0,
    batch_scenes: int = 256,
    out: str | Path = "predictions.npz",
    progress: bool = False,
) -> dict[str, Any]:
    """Predict every agent of the folds' split and write ``out``; return a summary dict."""
    from t2fpv_bench.pipeline import run_inference
    from t2fpv_bench.predictions import KEY_FIELDS, write_predictions

    if batch_scenes < 1:
        raise PluginError(f"--batch-scenes must be >= 1, got {batch_scenes}")
    folds = list(dict.fromkeys(folds)) if folds else list(FOLDS)
    imp, imp_info = instantiate("imputer", imputer)
    pred_obj, pred_info = instantiate("predictor", predictor)
    corr, corr_info = (None, None)
    if corrector is not None:
        corr, corr_info = instantiate("corrector", corrector)
    splits = {fold: dataset.split(fold, split) for fold in folds}
    counts = {fold: sd.num_agents for fold, sd in splits.items()}
    pred = np.empty((sum(counts.values()), K, PRED_LEN, 2), dtype=np.float32)
    keys: dict[str, list[np.ndarray]] = {k: [] for k in KEY_FIELDS}
    lo = 0
    for fold, sd in splits.items():
        run_inference(sd, imp, pred_obj, corr, k=K, seed=seed, batch_scenes=batch_scenes,
                      progress=progress, out=pred[lo:lo + counts[fold]])
        lo += counts[fold]
        for name, value in sd.agent_keys().items():
            keys[name].append(np.asarray(value))
    metadata = {
        "format": PREDICTIONS_FORMAT,
        "format_version": 1,
        "bench_version": __version__,
        "dataset_hash": dataset.content_hash,
        "dataset_source": dataset.source,
        "split": split,
        "folds": folds,
        "k": K,
        "seed": int(seed),
        "batch_scenes": int(batch_scenes),
        "imputer": imp_info,
        "corrector": corr_info,
        "predictor": pred_info,
    }
    joined = {k: np.concatenate(v) for k, v in keys.items()}
    path = write_predictions(out, joined, pred, metadata)
    return {"out": str(path), "num_agents": int(sum(counts.values())), "agents": counts,
            "metadata": metadata}


def run(args: argparse.Namespace) -> int:
    """Handle ``predict``."""
    from t2fpv_bench.dataset import Dataset

    summary = predict(
        Dataset.open(args.dataset), args.imputer, args.predictor, args.corrector, args.fold,
        args.split, args.seed, args.batch_scenes, args.out, progress=True,
    )
    if args.json:
        print(json.dumps(summary, sort_keys=True, allow_nan=False))
    else:
        per = ", ".join(f"{f} {n}" for f, n in summary["agents"].items())
        print(f"wrote {summary['out']}: {summary['num_agents']} agents x K={K} ({per})")
    return 0
