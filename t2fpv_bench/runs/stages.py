"""The two training stages of a fold.

1. A trainable imputer trains first, in its own stage, and is cached under
   ``cache_root()/imputers/<key>`` (key: dataset content hash, fold, the imputer's identity
   and configuration, its stage settings and the seed), so every predictor of that fold and seed
   reuses the same imputer.  The cached model records the dataset it was trained on.
2. The corrector and the predictor train together on the summed loss (the predictor's
   :class:`~t2fpv_bench.api.TrainingSpec`, or the corrector's when the predictor is fixed),
   scoring validation minADE (K = 20) after every epoch and keeping the best epoch.

   A corrector that asks to be trained separately (``trains_separately`` True, CoFE's
   ``stage="separate"``, the paper's Table V) trains first instead, on its own loss alone over
   the imputer's histories, selected by validation history error
   (:func:`train_corrector_alone`); it is then frozen (no parameter requires grad) and the
   predictor trains after it as after a fixed corrector.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from t2fpv_bench.api import plugin_label
from t2fpv_bench.arrays import to_numpy
from t2fpv_bench.batch import TrainingBatch, scene_rows
from t2fpv_bench.constants import K
from t2fpv_bench.dataset import seeded_scenes
from t2fpv_bench.errors import BenchError
from t2fpv_bench.jsonio import content_sha256
from t2fpv_bench.runs.plugins import describe, trainable
from t2fpv_bench.tables import plural
from t2fpv_bench.training.checkpoint import CHECKPOINT_VERSION, load_checkpoint, save_atomic
from t2fpv_bench.training.loop import PluginFailure, StageResult, StageSettings, train_stage
from t2fpv_bench.training.profiles import Profile


def guarded(fn: Callable[[], Any], who: str) -> Any:
    """Call ``fn`` (a call into plugin ``who``); turn an exception into a
    :class:`PluginFailure` naming the plugin (the pipeline's own errors already name it)."""
    try:
        return fn()
    except (PluginFailure, KeyboardInterrupt):
        raise
    except BenchError as exc:
        raise PluginFailure("", str(exc)) from None
    except Exception as exc:
        raise PluginFailure(who, f"raised {type(exc).__name__}: {exc}") from None


def check_predictions(pred: Any, num_agents: int, predictor: Any) -> np.ndarray:
    """``pred`` as float32 [A, K, 12, 2], or a :class:`PluginFailure` naming the predictor."""
    label = plugin_label(predictor)
    pred = to_numpy(pred)
    shape = (num_agents, K, 12, 2)
    if pred.shape != shape:
        raise PluginFailure(label, f"returned predictions of shape {pred.shape}, expected "
                            f"{shape}")
    if not np.isfinite(pred).all():
        bad = int((~np.isfinite(pred)).any(axis=(1, 2, 3)).sum())
        raise PluginFailure(label, f"returned non-finite predictions for {plural(bad, 'agent')}")
    return pred.astype(np.float32, copy=False)


def validation_batch(ds: Any, fold: str, profile: Profile, seed: int) -> TrainingBatch:
    """The fold's model-selection scenes (the profile's fixed seeded subset of val)."""
    val = ds.split(fold, "val")
    return val.training_batch(seeded_scenes(val.num_scenes, profile.max_val_scenes, seed))


def train_predictor(ds: Any, fold: str, profile: Profile, seed: int, settings: StageSettings,
                    imputer: Any, corrector: Any, predictor: Any, checkpoint: Path,
                    fingerprint: str, progress: bool, device: str = "cpu") -> StageResult:
    """Train corrector + predictor on the summed loss, select by validation minADE."""
    from t2fpv_bench import metrics
    from t2fpv_bench.pipeline import impute_history, run_inference

    modules = {plugin_label(m): m for m in (corrector, predictor) if trainable(m)}
    trains_corrector = corrector is not None and trainable(corrector)
    pred_label = plugin_label(predictor)

    def losses_on(tb: TrainingBatch) -> Callable[[np.ndarray], dict[str, torch.Tensor]]:
        """The summed-loss step over scenes of ``tb``."""
        # the history every batch starts from: the imputer's output, then a non-trainable
        # corrector and the post-processing, unless a trainable corrector comes between
        # imputation and post-processing (then both happen per batch below)
        base = guarded(lambda: impute_history(
            tb.inference(), imputer, None if trains_corrector else corrector,
            postprocess=not trains_corrector), plugin_label(imputer))
        base_t = torch.as_tensor(np.asarray(to_numpy(base), dtype=np.float32), device=device)
        tb_t = tb.to_torch(device=device)
        start = np.asarray(tb.scene_start)

        def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
            batch = tb_t.select_scenes(scenes)
            hist = base_t[torch.as_tensor(scene_rows(start, scenes)[0], device=device)]
            losses: dict[str, torch.Tensor] = {}
            if trains_corrector:
                label = plugin_label(corrector)
                out = guarded(lambda: corrector.loss(batch, hist), label)
                if not (isinstance(out, tuple) and len(out) == 2):
                    raise PluginFailure(label, "loss() must return (loss, corrected_history)")
                losses[label], hist = out
                hist = guarded(lambda: imputer.postprocess(hist), plugin_label(imputer))
            if trainable(predictor):
                losses[pred_label] = guarded(lambda: predictor.loss(batch, hist), pred_label)
            return losses

        return step

    tb = ds.split(fold, "train").training_batch()
    step = losses_on(tb)
    val_truth = validation_batch(ds, fold, profile, seed)
    if settings.selection == "val_loss":
        val_step = losses_on(val_truth)

        def validate() -> float:
            return validation_loss(modules, val_step, val_truth.num_scenes,
                                   settings.batch_scenes)
    else:
        val_batch, val_gt = val_truth.inference(), val_truth.gt_fut

        def validate() -> float:
            pred = guarded(lambda: run_inference(val_batch, imputer, predictor, corrector,
                                                 k=K, seed=seed), pred_label)
            pred = check_predictions(pred, val_batch.num_agents, predictor)
            ade, _ = metrics.min_ade_fde(pred, val_gt)
            return float(np.mean(ade))

    return train_stage(modules, tb.num_scenes, step, validate, settings, seed, checkpoint,
                       fingerprint, f"fold {fold}", progress)


def validation_loss(modules: Mapping[str, torch.nn.Module],
                    step: Callable[[np.ndarray], Mapping[str, torch.Tensor]],
                    num_scenes: int, batch_scenes: int) -> float:
    """The mean over scenes, in batches of ``batch_scenes`` in scene order, of the summed
    losses ``step`` returns, with ``modules`` in eval mode and no gradients (the
    ``val_loss`` selection)."""
    for m in modules.values():
        m.eval()
    total, weight = 0.0, 0
    with torch.no_grad():
        for i in range(0, num_scenes, batch_scenes):
            scenes = np.arange(i, min(i + batch_scenes, num_scenes))
            total += float(sum(step(scenes).values())) * len(scenes)
            weight += len(scenes)
    return total / max(weight, 1)


def trains_separately(corrector: Any) -> bool:
    """True when ``corrector`` is trainable and asks to train before the predictor, alone."""
    return trainable(corrector) and bool(getattr(corrector, "trains_separately", False))


def train_corrector_alone(ds: Any, fold: str, profile: Profile, seed: int, imputer: Any,
                          corrector: torch.nn.Module, checkpoint: Path, fingerprint: str,
                          progress: bool, device: str = "cpu",
                          freeze: bool = False) -> dict[str, Any]:
    """Train ``corrector`` on its own loss over the imputer's histories of the fold's train
    split (the corrector's spec under the profile), select the epoch by validation history
    error (all points), load the best weights and, with ``freeze``, make none of its
    parameters require grad; return the stage summary.  Resumes from ``checkpoint``."""
    from t2fpv_bench import metrics
    from t2fpv_bench.pipeline import impute_history

    label = plugin_label(corrector)
    settings = profile.stage_settings(type(corrector).training_spec, type(corrector).name)
    tb = ds.split(fold, "train").training_batch()
    base = torch.as_tensor(np.asarray(
        guarded(lambda: impute_history(tb.inference(), imputer, postprocess=False),
                plugin_label(imputer)), dtype=np.float32), device=device)
    tb_t, start = tb.to_torch(device=device), np.asarray(tb.scene_start)
    val = validation_batch(ds, fold, profile, seed)

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        hist = base[torch.as_tensor(scene_rows(start, scenes)[0], device=device)]
        out = guarded(lambda: corrector.loss(tb_t.select_scenes(scenes), hist), label)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise PluginFailure(label, "loss() must return (loss, corrected_history)")
        return {label: out[0]}

    def validate() -> float:
        hist = guarded(lambda: impute_history(val.inference(), imputer, corrector), label)
        return float(metrics.history_error(to_numpy(hist), val.gt_hist, val.valid)["all"])

    result = train_stage({label: corrector}, tb.num_scenes, step, validate, settings, seed,
                         checkpoint, fingerprint, f"fold {fold} corrector", progress)
    corrector.load_state_dict(result.best_state[label])
    corrector.eval()
    if freeze:
        corrector.requires_grad_(False)
    return {"best_epoch": result.best_epoch, "best_val_history_error": result.best_score,
            "epochs": result.epoch_log, "train_time_s": result.train_time_s,
            "settings": settings.to_dict()}


class DatasetMismatch(BenchError):
    """A trained model is used on a dataset other than the one it was trained on."""


def check_trained_on(model_file: Path, checkpoint: dict[str, Any], content_hash: str) -> None:
    """Refuse a trained model whose recorded dataset is not ``content_hash``."""
    trained_on = checkpoint.get("dataset_hash")
    if trained_on != content_hash:
        raise DatasetMismatch(
            f"{model_file}: this model was trained on dataset {trained_on}, not on "
            f"{content_hash}; train it on this dataset (remove the file or use another cache)")


def train_imputer(ds: Any, fold: str, profile: Profile, seed: int, imputer: torch.nn.Module,
                  cache: Path, progress: bool, device: str = "cpu") -> dict[str, Any]:
    """Train a trainable imputer on ``fold`` (or load it from the cache); return its stage
    summary (cache key, whether it was cached, best epoch, epoch log, settings).  Concurrent
    callers with the same key train it once: the others wait and load the cached model."""
    cls = type(imputer)
    settings = profile.stage_settings(cls.training_spec, cls.name, "imputer")
    identity = {
        "dataset": ds.content_hash, "fold": fold, "seed": seed,
        "imputer": describe(cls), "config": imputer.get_config(),
        "settings": settings.to_dict(), "val_scenes": profile.max_val_scenes,
    }
    key = content_sha256(identity)
    folder = cache / "imputers" / key
    with cache_lock(folder):  # a second trainer of the same key waits, then loads the model
        return _train_imputer_locked(ds, fold, profile, seed, imputer, settings, folder, key,
                                     progress, device)


@contextmanager
def cache_lock(folder: Path) -> Iterator[None]:
    """Hold the exclusive lock of cache entry ``folder`` (created), waiting while another
    process holds it; the operating system releases it when the holder dies."""
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _train_imputer_locked(ds: Any, fold: str, profile: Profile, seed: int,
                          imputer: torch.nn.Module, settings: StageSettings, folder: Path,
                          key: str, progress: bool, device: str) -> dict[str, Any]:
    from t2fpv_bench import metrics
    from t2fpv_bench.pipeline import impute_history

    final = folder / "model.pt"
    label = plugin_label(imputer)
    if final.exists():
        ck = load_checkpoint(final)
        if ck.get("fingerprint") == key:
            check_trained_on(final, ck, ds.content_hash)
            imputer.load_state_dict(ck["state"])
            return {"cache_key": key, "cached": True, **ck["summary"]}

    train = ds.split(fold, "train")
    tb_t = train.training_batch().to_torch(device=device)
    val_truth = validation_batch(ds, fold, profile, seed)
    val_batch, gt_hist, valid = val_truth.inference(), val_truth.gt_hist, val_truth.valid

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        batch = tb_t.select_scenes(scenes)
        return {label: guarded(lambda: imputer.loss(batch), label)}

    def history_error() -> float:
        hist = guarded(lambda: impute_history(val_batch, imputer), label)
        return float(metrics.history_error(to_numpy(hist), gt_hist, valid)["all"])

    def val_loss() -> float:
        val_t = val_truth.to_torch(device=device)
        return validation_loss({label: imputer}, lambda scenes: {label: guarded(
            lambda: imputer.loss(val_t.select_scenes(scenes)), label)},
            val_truth.num_scenes, settings.batch_scenes)

    by_loss = settings.selection == "val_loss"
    result = train_stage({label: imputer}, train.num_scenes, step,
                         val_loss if by_loss else history_error, settings, seed,
                         folder / "checkpoint.pt", key, f"fold {fold} imputer", progress)
    imputer.load_state_dict(result.best_state[label])
    best_error = history_error() if by_loss else result.best_score
    summary = {"best_epoch": result.best_epoch, "best_val_history_error": best_error,
               "best_val_score": result.best_score,
               "epochs": result.epoch_log, "train_time_s": result.train_time_s,
               "settings": settings.to_dict(), "dataset_hash": ds.content_hash}
    save_atomic({"version": CHECKPOINT_VERSION, "fingerprint": key,
                 "dataset_hash": ds.content_hash, "state": result.best_state[label],
                 "summary": summary}, final)
    return {"cache_key": key, "cached": False, **summary}
