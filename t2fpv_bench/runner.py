"""Benchmark runs: one (imputer, corrector or none, predictor) x profile x seed over the folds.

Per leave-one-out fold the runner

1. trains a trainable imputer in its own stage (cached under
   ``cache_root()/imputers/<key>``, keyed by dataset content hash, fold, imputer identity and
   configuration, training settings and seed, so every predictor reuses it);
2. trains the corrector and the predictor together on the fold's train split (summed loss;
   AdamW, weight decay 0.01, constant lr, gradient clip norm 10, batches of 32 scenes shuffled
   per epoch by a seeded generator), scores validation minADE (K = 20) after every epoch and
   keeps the best epoch;
3. scores that epoch once on the complete held-out test split, writes the K = 20 test
   predictions (:func:`t2fpv_bench.predictions.write_predictions`) and the fold's numbers.

Every epoch ends in an atomic checkpoint, every fold in an atomic ``folds/<fold>.json`` and a
refreshed ``result.json``; running the same command again resumes where it stopped and gives
the numbers an uninterrupted run gives.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from t2fpv_bench.api import TrainingSpec
from t2fpv_bench.batch import OBS_LEN, TrainingBatch, scene_rows
from t2fpv_bench.errors import BenchError
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.training.checkpoint import (
    CHECKPOINT_VERSION,
    configure_torch,
    load_checkpoint,
    save_atomic,
    seed_everything,
)
from t2fpv_bench.training.loop import (
    PluginFailure,
    StageSettings,
    TrainingFailed,
    train_stage,
)
from t2fpv_bench.training.profiles import Profile, get_profile
from t2fpv_bench.training.record import (
    SCHEMA_VERSION,
    code_version,
    environment,
    read_json,
    write_json_atomic,
)

__all__ = ["RunConfig", "RunError", "TrainingFailed", "run", "run_dir_name"]

K = 20


class RunError(BenchError):
    """A run cannot start (bad fold, conflicting run directory, ...)."""


@dataclass
class RunConfig:
    """Everything that defines a run.  Plugin names are registry names or ``pkg.mod:Class``."""

    imputer: str
    predictor: str
    corrector: str | None = None
    corrector_options: dict[str, Any] = field(default_factory=dict)
    profile: str | Profile = "paper"
    folds: Sequence[str] = FOLDS
    seed: int = 1
    dataset: Path | None = None
    raw: Path | None = None
    out: Path | None = None
    workers: int = 1
    threads: int = 1
    lr: float | None = None
    progress: bool = True


# ----------------------------------------------------------------------------- plugins


@dataclass
class _Plugins:
    imputer_cls: type
    corrector_cls: type | None
    predictor_cls: type
    corrector_options: dict[str, Any]

    def make_imputer(self) -> Any:
        return self.imputer_cls()

    def make_corrector(self) -> Any:
        return None if self.corrector_cls is None else self.corrector_cls(
            **self.corrector_options)

    def make_predictor(self) -> Any:
        return self.predictor_cls()


def _label(obj_or_cls: Any) -> str:
    cls = obj_or_cls if isinstance(obj_or_cls, type) else type(obj_or_cls)
    return f"{cls.kind} '{cls.name or cls.__name__}'"


def _trainable(obj: Any) -> bool:
    return isinstance(obj, torch.nn.Module) and any(
        p.requires_grad for p in obj.parameters())


def _load_plugins(config: RunConfig) -> _Plugins:
    from t2fpv_bench.registry import load_plugin

    imp = load_plugin("imputer", config.imputer)
    pred = load_plugin("predictor", config.predictor)
    corr = load_plugin("corrector", config.corrector) if config.corrector else None
    if corr is not None and config.corrector_options:
        params = inspect.signature(corr.__init__).parameters
        unknown = [k for k in config.corrector_options if k not in params]
        if unknown:
            raise RunError(
                f"corrector '{corr.name}' takes no option {', '.join(unknown)} "
                f"(its options: {', '.join(p for p in params if p != 'self') or 'none'})"
            )
    return _Plugins(imp, corr, pred, dict(config.corrector_options))


def _stage_spec(corrector: Any, predictor: Any) -> TrainingSpec:
    """The training spec of the corrector + predictor stage: the predictor's, else (a fixed
    predictor after a trainable corrector) the corrector's."""
    if _trainable(predictor) or corrector is None:
        return type(predictor).training
    return type(corrector).training


def _guarded(fn: Callable[[], Any], who: str) -> Any:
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


# ----------------------------------------------------------------------------- dataset


def default_dataset_key(raw_dir: Path, source: str = "sim", seed: int = 0) -> str:
    """Cache key of the default dataset built from ``raw_dir``: the raw content, the source, the
    seed, the builder version and every builder parameter (so a parameter change rebuilds)."""
    from t2fpv_bench import __version__
    from t2fpv_bench.dataset.build import build_params
    from t2fpv_bench.perception.params import PerceptionParams
    from t2fpv_bench.raw import SPLITS, sha256_file, split_files

    raw_hashes = {}
    for fold in FOLDS:
        for split in SPLITS:
            for path in split_files(raw_dir, fold, split):
                raw_hashes[f"{fold}/{split}/{path.name}"] = sha256_file(path)
    blob = json.dumps({"raw": raw_hashes, "source": source, "seed": seed,
                       "builder_version": __version__,
                       "params": build_params(source, PerceptionParams())}, sort_keys=True)
    return f"{source}-{hashlib.sha256(blob.encode()).hexdigest()[:16]}"


def open_dataset(dataset: Path | None, raw: Path | None, workers: int = 1,
                 progress: bool = True) -> Any:
    """Open ``dataset``, or build/reuse the default ``sim`` dataset of the raw data."""
    from t2fpv_bench.dataset import Dataset

    if dataset is not None:
        return Dataset.open(Path(dataset))
    from t2fpv_bench.raw import cache_root, resolve_raw_dir

    raw_dir = resolve_raw_dir(raw)
    path = cache_root() / "datasets" / default_dataset_key(raw_dir)
    if not (path / "manifest.json").exists():
        from t2fpv_bench.dataset.build import build_dataset

        build_dataset(raw_dir, path, source="sim", seed=0, workers=workers, progress=progress)
    return Dataset.open(path)


def _subset(num_scenes: int, cap: int | None, seed: int) -> np.ndarray | None:
    """A fixed seeded subset of scene numbers (sorted), or None for all."""
    if cap is None or cap >= num_scenes:
        return None
    rng = np.random.default_rng([int(seed), 7])
    return np.sort(rng.choice(num_scenes, size=cap, replace=False))


# ----------------------------------------------------------------------------- run


def run_dir_name(imputer: str, corrector: str | None, predictor: str, profile: str,
                 seed: int) -> str:
    """``<imputer>-<corrector or none>-<predictor>-<profile>-seed<N>`` (names reduced to
    letters, digits, ``_``, ``.`` and ``+``)."""
    parts = [imputer, corrector or "none", predictor, profile]
    safe = [re.sub(r"[^A-Za-z0-9_.+]", "_", p) for p in parts]
    return "-".join(safe) + f"-seed{seed}"


def _corrector_token(cls: type | None, options: dict[str, Any]) -> str | None:
    if cls is None:
        return None
    token = cls.name or cls.__name__
    mode = options.get("mode")
    if mode and mode != "faithful":
        token += f"_{mode}"
    return token


_DESCRIPTIONS: dict[type, dict[str, Any]] = {}


def _describe(cls: type | None) -> dict[str, Any] | None:
    """``registry.describe_plugin`` (memoised: finding the distribution is slow)."""
    if cls is None:
        return None
    if cls not in _DESCRIPTIONS:
        from t2fpv_bench.registry import describe_plugin

        _DESCRIPTIONS[cls] = describe_plugin(cls)
    return dict(_DESCRIPTIONS[cls])


def _sha256(path: Path) -> str:
    from t2fpv_bench.raw import sha256_file

    return sha256_file(path)


def run(config: RunConfig) -> dict[str, Any]:
    """Run (or resume) a benchmark run; return the result record (also in ``result.json``).

    A plugin failure raises :class:`TrainingFailed` after the record of the finished folds has
    been written with ``status: "failed"``.
    """
    profile = config.profile if isinstance(config.profile, Profile) else get_profile(
        config.profile)
    folds = list(dict.fromkeys(config.folds))
    bad = [f for f in folds if f not in FOLDS]
    if bad or not folds:
        raise RunError(f"unknown fold {', '.join(bad) or '(none)'}: expected some of "
                       f"{', '.join(FOLDS)}")
    configure_torch(config.threads)
    plugins = _load_plugins(config)
    ds = open_dataset(config.dataset, config.raw, config.workers, config.progress)

    seed_everything(config.seed)
    probe = {"imputer": plugins.make_imputer(), "corrector": plugins.make_corrector(),
             "predictor": plugins.make_predictor()}
    spec = _stage_spec(probe["corrector"], probe["predictor"])
    settings = StageSettings.from_spec(spec, profile.epochs, profile.max_train_batches,
                                       lr=config.lr)
    identity = {
        "schema_version": SCHEMA_VERSION,
        "plugins": {kind: _describe(type(obj)) if obj is not None else None
                    for kind, obj in probe.items()},
        "plugin_config": {kind: obj.get_config() if obj is not None else None
                          for kind, obj in probe.items()},
        "profile": profile.to_dict(),
        "training": {**settings.to_dict(), "k": K, "selection": "best validation min_ade",
                     "val_scenes": profile.max_val_scenes},
        "seed": int(config.seed),
        "dataset": {"content_hash": ds.content_hash, "source": ds.source},
    }
    identity = json.loads(json.dumps(identity, default=str))
    fingerprint = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()

    name = run_dir_name(
        type(probe["imputer"]).name or plugins.imputer_cls.__name__,
        _corrector_token(plugins.corrector_cls, plugins.corrector_options),
        type(probe["predictor"]).name or plugins.predictor_cls.__name__,
        profile.name, config.seed)
    run_dir = Path(config.out) if config.out is not None else Path("runs") / name
    run_dir.mkdir(parents=True, exist_ok=True)
    config.out = run_dir
    ident_path = run_dir / "run.json"
    if ident_path.exists():
        old = read_json(ident_path)
        if old.get("fingerprint") != fingerprint:
            raise RunError(
                f"{run_dir} holds a run with different settings (plugins, profile, seed or "
                "dataset); pass another --out or remove that directory"
            )
    else:
        write_json_atomic({"fingerprint": fingerprint, **identity}, ident_path)

    ctx = _RunContext(config, profile, plugins, ds, settings, fingerprint, run_dir)
    record = {
        "schema_version": SCHEMA_VERSION,
        "run": name,
        "status": "running",
        **{k: v for k, v in identity.items() if k != "schema_version"},
        "dataset": {**identity["dataset"],
                    "format_version": ds.manifest.get("format_version"),
                    "builder_version": ds.manifest.get("builder_version")},
        "code": code_version(),
        "environment": environment(config.threads),
        "folds_requested": folds,
        "folds": {},
        "average": None,
        "error": None,
    }
    results: dict[str, dict[str, Any]] = {}
    for fold in FOLDS:  # keep finished folds from earlier invocations (other --folds)
        done = _finished_fold(run_dir, fold, fingerprint)
        if done is not None:
            results[fold] = done
    try:
        for fold in folds:
            if fold in results:
                continue
            results[fold] = ctx.run_fold(fold)
            write_json_atomic(results[fold], run_dir / "folds" / f"{fold}.json")
            if config.progress:
                r = results[fold]
                print(f"fold {fold}: minADE {r['test']['min_ade']:.4f} minFDE "
                      f"{r['test']['min_fde']:.4f} (best epoch {r['best_epoch']}, "
                      f"{r['num_agents']} test agents)", file=sys.stderr)
            _finish_record(record, results, "running")
            write_json_atomic(record, run_dir / "result.json")
    except TrainingFailed as exc:
        _finish_record(record, results, "failed")
        record["error"] = str(exc)
        write_json_atomic(record, run_dir / "result.json")
        raise
    missing = [f for f in folds if f not in results]
    _finish_record(record, results, "complete" if not missing else "failed")
    write_json_atomic(record, run_dir / "result.json")
    return record


def _finished_fold(run_dir: Path, fold: str, fingerprint: str) -> dict[str, Any] | None:
    path = run_dir / "folds" / f"{fold}.json"
    if not path.exists():
        return None
    rec = read_json(path)
    pred = run_dir / rec.get("predictions", "")
    if rec.get("fingerprint") != fingerprint or not pred.is_file():
        return None
    if _sha256(pred) != rec.get("predictions_sha256"):
        return None
    return rec


def _finish_record(record: dict[str, Any], results: dict[str, dict[str, Any]],
                   status: str) -> None:
    from t2fpv_bench.metrics import fold_average

    ordered = {f: results[f] for f in FOLDS if f in results}
    record["folds"] = {f: {k: v for k, v in r.items() if k != "fingerprint"}
                       for f, r in ordered.items()}
    record["average"] = None
    if ordered:
        avg = fold_average({f: r["test"] for f, r in ordered.items()})
        hist = fold_average({f: r["history_error"] for f, r in ordered.items()})
        record["average"] = {**avg, "history_error": hist, "folds": list(ordered),
                             "all_folds": len(ordered) == len(FOLDS)}
    record["status"] = status


class _RunContext:
    """State shared by the folds of one run."""

    def __init__(self, config: RunConfig, profile: Profile, plugins: _Plugins, ds: Any,
                 settings: StageSettings, fingerprint: str, run_dir: Path) -> None:
        self.config = config
        self.profile = profile
        self.plugins = plugins
        self.ds = ds
        self.settings = settings
        self.fingerprint = fingerprint
        self.run_dir = run_dir
        self.seed = int(config.seed)

    # -- stages -------------------------------------------------------------------------

    def run_fold(self, fold: str) -> dict[str, Any]:
        """Train (or resume) and test one fold; return its record."""
        from t2fpv_bench import metrics
        from t2fpv_bench.pipeline import impute_history, run_inference
        from t2fpv_bench.predictions import read_predictions, score_split, write_predictions

        seed_everything(self.seed)
        imputer = self.plugins.make_imputer()
        imputer_stage = None
        if _trainable(imputer):
            imputer_stage = self.train_imputer(fold, imputer)
        if isinstance(imputer, torch.nn.Module):
            imputer.eval()

        seed_everything(self.seed)  # same start whether or not the imputer came from cache
        corrector = self.plugins.make_corrector()
        predictor = self.plugins.make_predictor()

        stage: dict[str, Any] = {"trained": False}
        modules = {_label(m): m for m in (corrector, predictor) if _trainable(m)}
        if modules:
            result = self.train_predictor(fold, imputer, corrector, predictor, modules)
            for label, module in modules.items():
                module.load_state_dict(result.best_state[label])
            stage = {"trained": True, "best_epoch": result.best_epoch,
                     "best_val_min_ade": result.best_score, "epochs": result.epoch_log,
                     "train_time_s": result.train_time_s}

        t0 = time.perf_counter()
        test = self.ds.split(fold, "test")
        batch = test.scene_batch()
        arrays = test.arrays
        pred_rel = Path("predictions") / f"{fold}.npz"
        try:
            hist_after = np.empty((batch.num_agents, OBS_LEN, 2))
            pred = _guarded(lambda: run_inference(batch, imputer, predictor, corrector, k=K,
                                                  seed=self.seed, progress=self.config.progress,
                                                  history_out=hist_after), _label(predictor))
            pred = _check_predictions(pred, batch.num_agents, predictor)
            hist_before = hist_after if corrector is None else _guarded(
                lambda: impute_history(batch, imputer), _label(imputer))
        except PluginFailure as exc:
            raise TrainingFailed(f"{exc} (fold {fold}, test)") from None
        meta = {"dataset_hash": self.ds.content_hash, "fold": fold, "split": "test",
                "run": self.run_dir.name, "seed": self.seed, "profile": self.profile.name,
                "plugins": {k: _describe(type(v)) for k, v in
                            (("imputer", imputer), ("corrector", corrector),
                             ("predictor", predictor)) if v is not None}}
        write_predictions(self.run_dir / pred_rel, test.agent_keys(), pred, metadata=meta)
        # score exactly what is stored, the way `t2fpv-bench evaluate` scores it
        summary = score_split(read_predictions(self.run_dir / pred_rel), None, test,
                              where=str(self.run_dir / pred_rel))
        test_time = time.perf_counter() - t0
        return {
            "fingerprint": self.fingerprint,
            "fold": fold,
            "test": summary,
            "history_error": {
                "imputed": metrics.history_error(_np(hist_before), arrays["gt_hist"],
                                                 arrays["valid"]),
                "final": metrics.history_error(_np(hist_after), arrays["gt_hist"],
                                               arrays["valid"]),
            },
            "num_agents": int(batch.num_agents),
            "num_scenes": int(batch.num_scenes),
            "best_epoch": stage.get("best_epoch"),
            "training": stage,
            "imputer_stage": imputer_stage,
            "train_time_s": stage.get("train_time_s", 0.0),
            "test_time_s": test_time,
            "predictions": pred_rel.as_posix(),
            "predictions_sha256": _sha256(self.run_dir / pred_rel),
        }

    def train_predictor(self, fold: str, imputer: Any, corrector: Any, predictor: Any,
                        modules: dict[str, torch.nn.Module]) -> Any:
        """Train corrector + predictor on the summed loss, select by validation minADE."""
        from t2fpv_bench import metrics
        from t2fpv_bench.pipeline import impute_history, run_inference

        train = self.ds.split(fold, "train")
        tb = train.training_batch()
        scene_np = tb.inference()
        trains_corrector = corrector is not None and _trainable(corrector)
        # the history every training batch starts from: the imputer's output, then a
        # non-trainable corrector and the post-processing, unless a trainable corrector comes
        # between imputation and post-processing (then both happen per batch below)
        base = _guarded(lambda: impute_history(
            scene_np, imputer, None if trains_corrector else corrector,
            postprocess=not trains_corrector), _label(imputer))
        base_t = torch.as_tensor(np.asarray(_np(base), dtype=np.float32))
        tb_t = tb.to_torch()
        start = np.asarray(tb.scene_start)
        pred_label = _label(predictor)

        def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
            batch = tb_t.select_scenes(scenes)
            hist = base_t[torch.as_tensor(scene_rows(start, scenes)[0])]
            losses: dict[str, torch.Tensor] = {}
            if trains_corrector:
                label = _label(corrector)
                out = _guarded(lambda: corrector.loss(batch, hist), label)
                if not (isinstance(out, tuple) and len(out) == 2):
                    raise PluginFailure(label, "loss() must return (loss, corrected_history)")
                losses[label], hist = out
                hist = _guarded(lambda: imputer.postprocess(hist), _label(imputer))
            if _trainable(predictor):
                losses[pred_label] = _guarded(lambda: predictor.loss(batch, hist), pred_label)
            return losses

        val_truth = self.validation_batch(fold)
        val_batch, val_gt = val_truth.inference(), val_truth.gt_fut

        def validate() -> float:
            pred = _guarded(lambda: run_inference(val_batch, imputer, predictor, corrector,
                                                  k=K, seed=self.seed), pred_label)
            pred = _check_predictions(pred, val_batch.num_agents, predictor)
            ade, _ = metrics.min_ade_fde(pred, val_gt)
            return float(np.mean(ade))

        return train_stage(modules, tb.num_scenes, step, validate, self.settings, self.seed,
                           self.run_dir / "checkpoints" / f"{fold}.pt", self.fingerprint,
                           f"fold {fold}", self.config.progress)

    def validation_batch(self, fold: str) -> TrainingBatch:
        """The fold's model-selection scenes (the profile's fixed seeded subset of val)."""
        val = self.ds.split(fold, "val")
        return val.training_batch(_subset(val.num_scenes, self.profile.max_val_scenes, self.seed))

    def train_imputer(self, fold: str, imputer: torch.nn.Module) -> dict[str, Any]:
        """Train a trainable imputer on ``fold`` (or load it from the cache)."""
        from t2fpv_bench import metrics
        from t2fpv_bench.pipeline import impute_history
        from t2fpv_bench.raw import cache_root

        cls = type(imputer)
        settings = StageSettings.from_spec(cls.training, self.profile.imputer_epochs,
                                           self.profile.max_train_batches)
        identity = {
            "dataset": self.ds.content_hash, "fold": fold, "seed": self.seed,
            "imputer": _describe(cls), "config": imputer.get_config(),
            "settings": settings.to_dict(), "val_scenes": self.profile.max_val_scenes,
        }
        identity = json.loads(json.dumps(identity, sort_keys=True, default=str))
        key = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()
        folder = cache_root() / "imputers" / key
        final = folder / "model.pt"
        label = _label(imputer)
        if final.exists():
            ck = load_checkpoint(final)
            if ck.get("fingerprint") == key:
                imputer.load_state_dict(ck["state"])
                return {"cache_key": key, "cached": True, **ck["summary"]}

        train = self.ds.split(fold, "train")
        tb_t = train.training_batch().to_torch()
        val_truth = self.validation_batch(fold)
        val_batch, gt_hist, valid = val_truth.inference(), val_truth.gt_hist, val_truth.valid

        def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
            batch = tb_t.select_scenes(scenes)
            return {label: _guarded(lambda: imputer.loss(batch), label)}

        def validate() -> float:
            hist = _guarded(lambda: impute_history(val_batch, imputer), label)
            return float(metrics.history_error(_np(hist), gt_hist, valid)["all"])

        result = train_stage({label: imputer}, train.num_scenes, step, validate, settings,
                             self.seed, folder / "checkpoint.pt", key,
                             f"fold {fold} imputer", self.config.progress)
        imputer.load_state_dict(result.best_state[label])
        summary = {"best_epoch": result.best_epoch, "best_val_history_error": result.best_score,
                   "epochs": result.epoch_log, "train_time_s": result.train_time_s,
                   "settings": settings.to_dict()}
        save_atomic({"version": CHECKPOINT_VERSION, "fingerprint": key,
                     "state": result.best_state[label], "summary": summary}, final)
        return {"cache_key": key, "cached": False, **summary}


# ----------------------------------------------------------------------------- helpers


def _np(value: Any) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def _check_predictions(pred: Any, num_agents: int, predictor: Any) -> np.ndarray:
    label = _label(predictor)
    pred = _np(pred)
    shape = (num_agents, K, 12, 2)
    if pred.shape != shape:
        raise PluginFailure(label, f"returned predictions of shape {pred.shape}, expected "
                            f"{shape}")
    if not np.isfinite(pred).all():
        bad = int((~np.isfinite(pred)).any(axis=(1, 2, 3)).sum())
        raise PluginFailure(label, f"returned non-finite predictions for {bad} agents")
    return pred.astype(np.float32, copy=False)


def format_table(record: dict[str, Any]) -> str:
    """Per-fold minADE/minFDE table and the fold average, as plain text."""
    lines = [f"{'fold':<8}{'minADE':>9}{'minFDE':>9}{'agents':>9}{'epoch':>7}"
             f"{'train_s':>9}{'test_s':>8}"]
    for fold, r in record["folds"].items():
        t = r["test"]
        epoch = "-" if r.get("best_epoch") is None else str(r["best_epoch"])
        lines.append(f"{fold:<8}{t['min_ade']:>9.4f}{t['min_fde']:>9.4f}{r['num_agents']:>9d}"
                     f"{epoch:>7}{r['train_time_s']:>9.1f}{r['test_time_s']:>8.1f}")
    avg = record.get("average")
    if avg:
        tag = "average" if avg.get("all_folds") else "avg*"
        lines.append(f"{tag:<8}{avg['min_ade']:>9.4f}{avg['min_fde']:>9.4f}")
        if not avg.get("all_folds"):
            lines.append(f"* over {', '.join(avg['folds'])} only (not all 5 folds)")
    return "\n".join(lines)

