"""The library under `predict` and `evaluate`: predictions files made and scored.

* :func:`predict` runs imputer -> [corrector] -> imputer.postprocess -> predictor (plugins
  constructed with their defaults; trainable ones from a weights file,
  :mod:`t2fpv_bench.weights`, with the configuration saved in it) on every scene of the chosen
  folds' split and writes the K = 20 sampled futures of every agent, keyed by stable agent ids,
  to one ``.npz`` (:mod:`t2fpv_bench.predictions`).  Each fold's split runs with the same seed,
  in chunks of ``batch_scenes`` scenes (chunk ``i`` gets a seed derived from the seed and
  ``i``); with the seed and chunking of a run, the predictions of its weights are the run's.
* :func:`evaluate` scores a predictions file against a dataset split.  The fold of every row is
  read off its ``raw_file`` id (``<fold>/<split>/<file>``), so one file may hold several folds.
  Without ``folds`` every fold present in the file is scored and every row must match an agent
  of its fold's split; with ``folds`` only those are scored and rows of other folds are ignored
  (and counted).  Each scored split must be complete: one prediction per agent, K = 20 samples.
  The harness takes the minimum over K.
* :func:`score_file` scores a file that holds exactly one split's agents.
* :func:`evaluation_table` is the per-fold table of an :func:`evaluate` result.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from t2fpv_bench import __version__
from t2fpv_bench.arrays import is_torch_module_class
from t2fpv_bench.atomic import check_output_file
from t2fpv_bench.constants import PRED_LEN, K
from t2fpv_bench.errors import PluginError, SubmissionError
from t2fpv_bench.metrics import SLICES, fold_average
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.seeds import check_seed
from t2fpv_bench.tables import Table

if TYPE_CHECKING:
    from t2fpv_bench.weights import Weights

#: ``format`` field of the metadata :func:`predict` writes.
PREDICTIONS_FORMAT = "t2fpv-bench-predictions"


def instantiate(kind: str, name: str,
                weights: Weights | None = None) -> tuple[Any, dict[str, Any]]:
    """Load a plugin through the registry and construct it: a torch plugin that ``weights`` (a
    :class:`~t2fpv_bench.weights.Weights`) holds with the configuration and state saved there,
    any other with its defaults; a trainable plugin without weights is refused.  Return it and
    its description (registry description plus ``config``)."""
    from t2fpv_bench.arrays import has_trainable_parameters
    from t2fpv_bench.registry import describe_plugin, load_plugin

    cls = load_plugin(kind, name)
    saved = weights.config(kind) if weights is not None else None
    torch_class = is_torch_module_class(cls)
    try:
        obj = cls(**saved) if torch_class and saved is not None else cls()
    except Exception as exc:
        how = f"the configuration in {weights.path}" if saved is not None else "its defaults"
        raise PluginError(
            f"{kind} {name!r} cannot be constructed with {how}: {type(exc).__name__}: {exc}"
        ) from exc
    if torch_class and saved is not None:
        weights.load_into(kind, obj)
    elif has_trainable_parameters(obj):
        raise PluginError(
            f"{kind} {name!r} is trainable (a torch module) and needs trained weights: pass "
            "--weights (a weights file, docs/plugins.md) or train it with `t2fpv-bench run`"
        )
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
    force: bool = False,
    weights: str | Path | None = None,
) -> dict[str, Any]:
    """Predict every agent of the folds' split and write ``out`` (an existing file only with
    ``force``; checked before any work); return a summary dict.

    ``weights`` (a weights file, or a directory of ``<fold>.pt``) gives the trained torch
    plugins; each fold is scored with its own fold's weights, and ``folds`` defaults to the
    folds the weights cover (else all five).
    """
    from t2fpv_bench.pipeline import run_inference
    from t2fpv_bench.predictions import KEY_FIELDS, write_predictions
    from t2fpv_bench.weights import weights_by_fold

    if batch_scenes < 1:
        raise PluginError(f"--batch-scenes must be >= 1, got {batch_scenes}")
    seed = check_seed(seed)
    check_output_file(out, "predictions file", force)
    folds = list(dict.fromkeys(folds)) if folds else None
    given = weights_by_fold(weights, folds) if weights is not None else None
    folds = list(given) if given is not None else folds or list(FOLDS)
    built = {}  # every fold's plugins, built (and their weights checked) before any work
    for fold in folds:
        w = given[fold] if given is not None else None
        if built and w is None:
            built[fold] = built[folds[0]]
            continue
        made = {kind: instantiate(kind, plugin, w) if plugin is not None else (None, None)
                for kind, plugin in (("imputer", imputer), ("corrector", corrector),
                                     ("predictor", predictor))}
        if w is not None:
            w.check_kinds({kind: obj for kind, (obj, _) in made.items()})
        built[fold] = made
    infos = {kind: info for kind, (_, info) in built[folds[0]].items()}
    splits = {fold: dataset.split(fold, split) for fold in folds}
    counts = {fold: sd.num_agents for fold, sd in splits.items()}
    pred = np.empty((sum(counts.values()), K, PRED_LEN, 2), dtype=np.float32)
    keys: dict[str, list[np.ndarray]] = {k: [] for k in KEY_FIELDS}
    lo = 0
    for fold, sd in splits.items():
        objs = {kind: obj for kind, (obj, _) in built[fold].items()}
        run_inference(sd, objs["imputer"], objs["predictor"], objs["corrector"], k=K,
                      seed=seed, batch_scenes=batch_scenes, progress=progress,
                      out=pred[lo:lo + counts[fold]])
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
        "imputer": infos["imputer"],
        "corrector": infos["corrector"],
        "predictor": infos["predictor"],
    }
    if given is not None:
        metadata["weights"] = {fold: w.describe() for fold, w in given.items()}
    joined = {k: np.concatenate(v) for k, v in keys.items()}
    path = write_predictions(out, joined, pred, metadata)
    return {"out": str(path), "num_agents": int(sum(counts.values())), "agents": counts,
            "metadata": metadata}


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


def score_file(pred_path: str | Path, split: Any) -> dict[str, Any]:
    """Score a predictions file that holds exactly the agents of one split (a ``SplitData``)."""
    from t2fpv_bench.predictions import read_predictions, score_split, size_bound

    preds = read_predictions(pred_path, max_bytes=size_bound(split.num_agents))
    if preds.k != K:
        raise SubmissionError(f"{pred_path}: 'pred' has K={preds.k} samples per agent, "
                              f"expected K={K}")
    return score_split(preds, None, split, where=str(pred_path))


def evaluation_table(result: dict[str, Any]) -> tuple[Table, Table]:
    """The two tables of an :func:`evaluate` result: per fold (pooled, median, ego, detections)
    and per missing-history slice (count, minADE/minFDE)."""
    d = result["dataset"]
    main = Table(["fold", "agents", "minADE", "minFDE", "medADE", "medFDE", "egoADE", "egoFDE",
                  "detADE", "detFDE"],
                 title=f"predictions {result['predictions']}  dataset {d['content_hash'][:12]} "
                 f"({d['source']})  split {result['split']}  K={result['k']}")
    rows = list(result["folds"].items())
    if result["average"] is not None:
        rows.append(("average", result["average"]))
    for name, s in rows:
        main.add(name, s["num_agents"], s["min_ade"], s["min_fde"], s["median_ade"],
                 s["median_fde"], s["ego_min_ade"], s["ego_min_fde"], s["det_min_ade"],
                 s["det_min_fde"])
    if result["average"] is not None and not result["all_folds"]:
        main.notes.append(f"(average over {len(result['folds'])} folds, not all {len(FOLDS)})")
    slices = Table(["fold", "missing history", "agents", "minADE", "minFDE"],
                   title="by the share of an agent's 8 history points that are missing "
                   "(egos: none)", align=["l", "l", "r", "r", "r"])
    for name, s in rows:
        for i, (label, _, _) in enumerate(SLICES):
            c = s["slices"][label]
            slices.add(name if i == 0 else "", label, c["count"], c["min_ade"], c["min_fde"])
    return main, slices


def _num_agents(dataset: Any, fold: str, split: str) -> int:
    card = dataset.stats.get(fold, {}).get(split, {})
    if "num_ego" in card and "num_dets" in card:
        return int(card["num_ego"]) + int(card["num_dets"])
    return dataset.split(fold, split).num_agents
