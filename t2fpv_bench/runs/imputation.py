"""Imputers compared without a predictor: the history error of imputer [+ corrector] per fold.

For every fold, a trainable imputer is trained (or taken from the cache) exactly as in a run's
imputer stage; a trainable corrector is trained on its own loss alone (CoFE "trained
separately", with no predictor), selected by validation history error.  Then the complete test
split is imputed [and corrected] and scored against the GT history over the detection rows
(the ego's history is perfect): all points, missing points, and the missing points before the
first, between, and after the last detection.

With ``out``, every finished fold is kept in that directory with the per-point errors its
numbers average (:mod:`~t2fpv_bench.runs.impute_dir`), for intervals computed afterwards
(``t2fpv-bench impute-compare``); a fold already finished there by the same configuration is
kept, not redone.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.api import plugin_label
from t2fpv_bench.arrays import is_torch_module
from t2fpv_bench.atomic import check_output_dir
from t2fpv_bench.jsonio import content_sha256, plain
from t2fpv_bench.metrics import HISTORY_KEYS, fold_average, summarize_history
from t2fpv_bench.raw import FOLDS, cache_root
from t2fpv_bench.runs.config import RunError
from t2fpv_bench.runs.identity import claim_run_dir
from t2fpv_bench.runs.impute_dir import KIND, finished_fold, point_errors, write_fold
from t2fpv_bench.runs.lock import run_lock
from t2fpv_bench.runs.plugins import PluginSet, describe, trainable
from t2fpv_bench.runs.stages import guarded, train_corrector_alone, train_imputer
from t2fpv_bench.seeds import check_seed
from t2fpv_bench.tables import Table
from t2fpv_bench.training.checkpoint import configure_torch, seed_everything
from t2fpv_bench.training.loop import PluginFailure, TrainingFailed
from t2fpv_bench.training.profiles import Profile, resolve_profile

#: The history-error columns, in table order.
COLUMNS = HISTORY_KEYS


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
    out: str | Path | None = None,
) -> dict[str, Any]:
    """History error of ``imputer`` [+ ``corrector``] on the test split of every fold; with
    ``out``, each fold is kept in that impute directory as it finishes (and a fold this
    configuration finished there before is read back instead of redone)."""
    prof = resolve_profile(profile)
    seed = check_seed(seed)
    folds = list(dict.fromkeys(folds or FOLDS))
    bad = [f for f in folds if f not in FOLDS]
    if bad:
        raise RunError(f"unknown fold {', '.join(bad)}: expected some of {', '.join(FOLDS)}")
    if out is not None:
        out = check_output_dir(out, "impute directory")  # before any work
    configure_torch(threads)
    plugins = PluginSet.from_names({"imputer": imputer, "corrector": corrector},
                                   {"imputer": imputer_options or {},
                                    "corrector": corrector_options or {}})
    per_fold: dict[str, Any] = {}
    fingerprint = None
    if out is not None:
        identity = _identity(ds, plugins, prof, seed, threads)
        fingerprint = content_sha256(identity)
        with run_lock(out):  # only while claiming: other folds may fill it at the same time
            claim_run_dir(out, identity, fingerprint)
        for fold in folds:
            kept = finished_fold(out, fold, fingerprint)
            if kept is not None:
                per_fold[fold] = kept
    todo = [f for f in folds if f not in per_fold]
    estimate = None
    if todo and (progress or prof.name == "paper"):  # as `run`: every training command says
        estimate = _estimate(ds, plugins, prof, todo, threads, progress)  # how long
    for fold in todo:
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
        errors = _test_errors(ds, fold, imp, corr)
        result = {
            "fold": fold, "num_det_rows": int(errors["final"].shape[0]),
            "imputed": summarize_history(errors["imputed"], errors["position"]),
            "final": summarize_history(errors["final"], errors["position"]),
            "imputer_stage": _stage_summary(imp_stage),
            "corrector_stage": _stage_summary(corr_stage),
            "time_s": time.perf_counter() - t0,
        }
        if out is not None:
            result = write_fold(out, fold, result, errors, fingerprint)
        per_fold[fold] = result
    per_fold = {f: per_fold[f] for f in folds}
    return {
        "dataset": {"content_hash": ds.content_hash, "source": ds.source},
        "plugins": {"imputer": describe(plugins.classes["imputer"]),
                    "corrector": describe(plugins.classes["corrector"])},
        "plugin_options": plugins.options,
        "profile": prof.name, "seed": int(seed), "threads": int(threads),
        "estimate": estimate, "out": None if out is None else str(out),
        "kept_folds": [f for f in folds if f not in todo],
        "folds": per_fold,
        "average": {"final": fold_average({f: r["final"] for f, r in per_fold.items()}),
                    "imputed": fold_average({f: r["imputed"] for f, r in per_fold.items()}),
                    "folds": list(per_fold), "all_folds": len(per_fold) == len(FOLDS)},
    }


def _identity(ds: Any, plugins: PluginSet, profile: Profile, seed: int,
              threads: int) -> dict[str, Any]:
    """What an impute directory's numbers depend on (``run.json``, less the fingerprint)."""
    built = {kind: plugins.make(kind) for kind in ("imputer", "corrector")}
    return plain({
        "kind": KIND,
        "plugins": {kind: describe(plugins.classes[kind]) for kind in built},
        "plugin_config": {kind: None if obj is None else obj.get_config()
                          for kind, obj in built.items()},
        "plugin_options": {kind: plugins.options[kind] for kind in built},
        "profile": profile.to_dict(), "seed": int(seed), "threads": int(threads),
        "dataset": {"content_hash": ds.content_hash, "source": ds.source},
    })


def _estimate(ds: Any, plugins: PluginSet, profile: Profile, folds: list[str], threads: int,
              progress: bool) -> dict[str, Any]:
    """The estimated time of the imputer stage, the corrector's own stage and the test split
    (:func:`~t2fpv_bench.runs.estimate.announce_estimate`, printed with ``progress``)."""
    from t2fpv_bench.runs.estimate import announce_estimate

    owner = plugins.classes["corrector"] or plugins.classes["imputer"]
    settings = profile.stage_settings(owner.training_spec, owner.name)
    return announce_estimate(plugins, ds, profile, folds, settings, "cpu", threads, progress)


def _test_errors(ds: Any, fold: str, imp: Any, corr: Any) -> dict[str, np.ndarray]:
    """The per-point errors (:func:`~t2fpv_bench.runs.impute_dir.point_errors`) of the imputed
    and of the final history over the test detection rows."""
    from t2fpv_bench.pipeline import impute_history

    test = ds.split(fold, "test")
    try:
        imputed = guarded(lambda: impute_history(test, imp), plugin_label(imp))
        final = imputed if corr is None else guarded(
            lambda: impute_history(test, imp, corr), plugin_label(corr))
    except PluginFailure as exc:
        raise TrainingFailed(f"{exc} (fold {fold}, test)") from None
    return point_errors(test, imputed, final)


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
