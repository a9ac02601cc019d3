"""`t2fpv-bench evaluate`: score a predictions file against a dataset split.

The fold of every prediction row is read off its ``raw_file`` id (``<fold>/<split>/<file>``),
so one file may hold several folds.  Without ``--fold`` every fold present in the file is scored
and every row must match an agent of its fold's split; with ``--fold`` only those folds are
scored and rows of other folds are ignored (and counted).  Each scored split must be complete:
one prediction per agent, K = 20 samples.  The harness takes the minimum over K.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.errors import SubmissionError
from t2fpv_bench.metrics import SLICES, K, fold_average
from t2fpv_bench.raw import FOLDS, SPLITS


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
    p.add_argument(
        "--fold",
        action="append",
        choices=FOLDS,
        metavar="FOLD",
        help=f"fold to score (repeatable; one of {', '.join(FOLDS)}); default: the folds "
        "present in the file",
    )
    p.add_argument("--split", default="test", choices=SPLITS, help="split to score (test)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def evaluate(
    pred_path: str | Path, dataset: Any, folds: list[str] | None = None, split: str = "test"
) -> dict[str, Any]:
    """Score ``pred_path`` against ``dataset`` (an open ``Dataset``); return the result dict."""
    from t2fpv_bench.predictions import read_predictions, row_folds, score_split, size_bound

    total = sum(_num_agents(dataset, f, split) for f in FOLDS)
    preds = read_predictions(pred_path, max_bytes=size_bound(total))
    where = str(pred_path)
    meta_hash = preds.metadata.get("dataset_hash")
    if meta_hash is not None and meta_hash != dataset.content_hash:
        raise SubmissionError(
            f"{where}: made for dataset {meta_hash}, but {dataset.root} is "
            f"{dataset.content_hash} (score it against the dataset it was made for)"
        )
    if preds.k != K:
        raise SubmissionError(
            f"{where}: 'pred' has K={preds.k} samples per agent, expected K={K}"
        )
    row_fold, row_split = row_folds(preds.keys["raw_file"])
    in_split = row_split == split
    present = [f for f in FOLDS if bool(np.any(in_split & (row_fold == f)))]
    selected = list(dict.fromkeys(folds)) if folds else present
    if not selected:
        raise SubmissionError(
            f"{where}: no prediction row belongs to a {split} split (raw_file should read "
            f"'<fold>/{split}/<file>'; folds are {', '.join(FOLDS)})"
        )
    chosen = np.isin(row_fold, selected)
    if not folds:
        stray = ~(in_split & chosen)
        if stray.any():
            i = int(np.argmax(stray))
            raise SubmissionError(
                f"{where}: {int(stray.sum())} prediction rows are not in a {split} split of "
                f"any fold, e.g. raw_file={str(preds.keys['raw_file'][i])!r}"
            )
    per_fold: dict[str, Any] = {}
    used = np.zeros(preds.num_agents, dtype=bool)
    for fold in selected:
        mask = chosen & (row_fold == fold) & in_split
        used |= mask
        rows = None if mask.all() else np.flatnonzero(mask)
        per_fold[fold] = score_split(
            preds, rows, dataset.split(fold, split), where=f"{where} ({fold}/{split})"
        )
    return {
        "predictions": str(pred_path),
        "dataset": {"path": str(dataset.root), "content_hash": dataset.content_hash,
                    "source": dataset.source},
        "split": split,
        "k": K,
        "folds": per_fold,
        "average": fold_average(per_fold) if len(per_fold) > 1 else None,
        "all_folds": sorted(per_fold) == sorted(FOLDS),
        "ignored_rows": int((~used).sum()),
        "metadata": preds.metadata,
    }


def run(args: argparse.Namespace) -> int:
    """Handle ``evaluate``."""
    from t2fpv_bench.dataset import Dataset

    result = evaluate(args.predictions, Dataset.open(args.dataset), args.fold, args.split)
    if args.json:
        print(json.dumps(result, sort_keys=True, allow_nan=False))
    else:
        print(format_table(result))
        if result["ignored_rows"]:
            print(
                f"note: ignored {result['ignored_rows']} prediction rows of other folds",
                file=sys.stderr,
            )
    return 0


def format_table(result: dict[str, Any]) -> str:
    """Return the plain-text table of an :func:`evaluate` result."""
    labels = [s[0] for s in SLICES]
    head = (
        f"{'fold':<8} {'agents':>7} {'minADE':>7} {'minFDE':>7} {'medADE':>7} {'medFDE':>7} "
        f"{'egoADE':>7} {'egoFDE':>7} {'detADE':>7} {'detFDE':>7}"
    )
    lines = [
        f"predictions {result['predictions']}  dataset {result['dataset']['content_hash'][:12]} "
        f"({result['dataset']['source']})  split {result['split']}  K={result['k']}",
        head,
    ]
    rows = list(result["folds"].items())
    if result["average"] is not None:
        rows.append(("average", result["average"]))
    for name, s in rows:
        lines.append(
            f"{name:<8} {s['num_agents']:>7} {_f(s['min_ade'])} {_f(s['min_fde'])} "
            f"{_f(s['median_ade'])} {_f(s['median_fde'])} {_f(s['ego_min_ade'])} "
            f"{_f(s['ego_min_fde'])} {_f(s['det_min_ade'])} {_f(s['det_min_fde'])}"
        )
    lines.append("")
    lines.append("by fraction of missing history points: count minADE/minFDE")
    lines.append(f"{'fold':<8} " + " ".join(f"{lab:>22}" for lab in labels))
    for name, s in rows:
        cells = []
        for lab in labels:
            c = s["slices"][lab]
            cells.append(f"{c['count']:>7} {_f(c['min_ade'], 6)}/{_f(c['min_fde'], 6).strip()}")
        lines.append(f"{name:<8} " + " ".join(f"{c:>22}" for c in cells))
    if result["average"] is not None and not result["all_folds"]:
        lines.append(f"(average over {len(result['folds'])} folds, not all {len(FOLDS)})")
    return "\n".join(lines)


def _f(value: float | None, width: int = 7) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.3f}"


def _num_agents(dataset: Any, fold: str, split: str) -> int:
    card = dataset.stats.get(fold, {}).get(split, {})
    if "num_ego" in card and "num_dets" in card:
        return int(card["num_ego"]) + int(card["num_dets"])
    return dataset.split(fold, split).num_agents
