"""Imputers compared without a predictor: the history error of imputer [+ corrector] per fold.

For every fold, a trainable imputer is trained (or taken from the cache) exactly as in a run's
imputer stage; a trainable corrector is trained on its own loss alone (CoFE "trained
separately", with no predictor), selected by validation history error.  Then the complete test
split is imputed [and corrected] and scored against the GT history over the detection rows
(the ego's history is perfect): all points, missing points, and the missing points before the
first, between, and after the last detection.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.api import plugin_label
from t2fpv_bench.arrays import is_torch_module
from t2fpv_bench.metrics import detection_history_error, fold_average
from t2fpv_bench.raw import FOLDS, cache_root
from t2fpv_bench.runs.config import RunError
from t2fpv_bench.runs.plugins import PluginSet, describe, trainable
from t2fpv_bench.runs.stages import guarded, train_corrector_alone, train_imputer
from t2fpv_bench.seeds import check_seed
from t2fpv_bench.tables import Table
from t2fpv_bench.training.checkpoint import configure_torch, seed_everything
from t2fpv_bench.training.loop import PluginFailure, TrainingFailed
from t2fpv_bench.training.profiles import Profile, resolve_profile

#: The history-error columns, in table order.
COLUMNS = ("all", "missing", "before_first", "between", "after_last")


def evaluate_imputation(
    ds: Any,
    imputer: str,
    corrector: str | None = None,
    imputer_options: dict[str, Any] | None = None,
    corrector_options: dict[str, Any] | None = None,
    folds: list[str] | None = None,
    profile: str | Profile = "paper",
    seed: int = 1,
    threads: int = 1,
    progress: bool = False,
) -> dict[str, Any]:
    """History error of ``imputer`` [+ ``corrector``] on the test split of every fold."""
    prof = resolve_profile(profile)
    seed = check_seed(seed)
    folds = list(dict.fromkeys(folds or FOLDS))
    bad = [f for f in folds if f not in FOLDS]
    if bad:
        raise RunError(f"unknown fold {', '.join(bad)}: expected some of {', '.join(FOLDS)}")
    configure_torch(threads)
    plugins = PluginSet.from_names({"imputer": imputer, "corrector": corrector},
                                   {"imputer": imputer_options or {},
                                    "corrector": corrector_options or {}})
    estimate = None
    if progress or prof.name == "paper":  # as `run`: every training command says how long
        estimate = _estimate(ds, plugins, prof, folds, threads, progress)
    per_fold: dict[str, Any] = {}
    for fold in folds:
        t0 = time.perf_counter()
        seed_everything(seed)
        imp = plugins.make("imputer")
        imp_stage = None
        if trainable(imp):
            imp_stage = train_imputer(ds, fold, prof, seed, imp, cache_root(), progress)
        if is_torch_module(imp):
            imp.eval()
        corr = plugins.make("corrector")
        corr_stage = None
        if corr is not None and trainable(corr):
            checkpoint = (Path(cache_root()) / "impute-correctors"
                          / f"{ds.content_hash[:16]}-{fold}.pt")
            if checkpoint.exists():
                checkpoint.unlink()  # a stand-alone corrector stage is cheap to redo
            corr_stage = train_corrector_alone(ds, fold, prof, seed, imp, corr, checkpoint,
                                               "impute", progress)
        imputed, final, n_det = _test_errors(ds, fold, imp, corr)
        per_fold[fold] = {
            "fold": fold, "num_det_rows": n_det, "imputed": imputed, "final": final,
            "imputer_stage": _stage_summary(imp_stage),
            "corrector_stage": _stage_summary(corr_stage),
            "time_s": time.perf_counter() - t0,
        }
    return {
        "dataset": {"content_hash": ds.content_hash, "source": ds.source},
        "plugins": {"imputer": describe(plugins.classes["imputer"]),
                    "corrector": describe(plugins.classes["corrector"])},
        "plugin_options": plugins.options,
        "profile": prof.name, "seed": int(seed), "estimate": estimate,
        "folds": per_fold,
        "average": {"final": fold_average({f: r["final"] for f, r in per_fold.items()}),
                    "imputed": fold_average({f: r["imputed"] for f, r in per_fold.items()}),
                    "folds": list(per_fold), "all_folds": len(per_fold) == len(FOLDS)},
    }


def _estimate(ds: Any, plugins: PluginSet, profile: Profile, folds: list[str], threads: int,
              progress: bool) -> dict[str, Any]:
    """The estimated time of the imputer stage, the corrector's own stage and the test split
    (:func:`~t2fpv_bench.runs.estimate.announce_estimate`, printed with ``progress``)."""
    from t2fpv_bench.runs.estimate import announce_estimate

    owner = plugins.classes["corrector"] or plugins.classes["imputer"]
    settings = profile.stage_settings(owner.training_spec, owner.name)
    return announce_estimate(plugins, ds, profile, folds, settings, "cpu", threads, progress)


def _test_errors(ds: Any, fold: str, imp: Any, corr: Any) -> tuple[dict, dict, int]:
    """History error of the imputed and of the final history over the test detection rows."""
    from t2fpv_bench.pipeline import impute_history

    test = ds.split(fold, "test")
    arrays = test.arrays
    det = ~np.asarray(arrays["is_ego"])
    try:
        imputed = guarded(lambda: impute_history(test, imp), plugin_label(imp))
        final = imputed if corr is None else guarded(
            lambda: impute_history(test, imp, corr), plugin_label(corr))
    except PluginFailure as exc:
        raise TrainingFailed(f"{exc} (fold {fold}, test)") from None

    def score(hist: np.ndarray) -> dict[str, Any]:
        return detection_history_error(hist, arrays["gt_hist"], arrays["valid"],
                                       arrays["is_ego"])

    return score(imputed), score(final), int(det.sum())


def _stage_summary(stage: dict[str, Any] | None) -> dict[str, Any] | None:
    """A stage summary with its learning curve (validation score per epoch)."""
    if stage is None:
        return None
    return {**{k: v for k, v in stage.items() if k != "epochs"},
            "val_curve": [e["val_score"] for e in stage.get("epochs", [])]}


def imputation_table(result: dict[str, Any]) -> Table:
    """Per-fold history error (m) of the final history over detection rows, and the average."""
    table = Table(["fold", "det rows", *COLUMNS],
                  title=f"history error (m) over detection rows, dataset "
                  f"{result['dataset']['content_hash'][:12]} ({result['dataset']['source']})")
    rows = list(result["folds"].items())
    for fold, r in rows:
        table.add(fold, r["num_det_rows"], *(r["final"][c] for c in COLUMNS))
    avg = result["average"]["final"]
    table.add("average", None, *(avg[c] for c in COLUMNS))
    if not result["average"]["all_folds"]:
        table.notes.append(f"(average over {', '.join(result['folds'])} only)")
    return table
