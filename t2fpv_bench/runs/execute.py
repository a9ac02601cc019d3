"""A benchmark run: one (imputer, corrector or none, predictor) x profile x seed over folds.

Every epoch ends in an atomic checkpoint, every fold in an atomic ``folds/<fold>.json`` and a
refreshed ``result.json``; the same command again resumes where it stopped and gives the
numbers an uninterrupted run gives.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path
from typing import Any

from t2fpv_bench.api import plugin_label
from t2fpv_bench.arrays import is_torch_module_class
from t2fpv_bench.atomic import check_output_dir
from t2fpv_bench.constants import K
from t2fpv_bench.jsonio import content_sha256, plain, read_json, write_json_atomic
from t2fpv_bench.raw import FOLDS, sha256_file
from t2fpv_bench.runs.config import RunConfig, RunError
from t2fpv_bench.runs.fold import FoldRunner
from t2fpv_bench.runs.lock import run_lock
from t2fpv_bench.runs.plugins import PluginSet, describe, identity_token, stage_owner
from t2fpv_bench.runs.record import SCHEMA_VERSION, FoldRecord, RunRecord, write_record
from t2fpv_bench.tables import plural
from t2fpv_bench.training.checkpoint import configure_torch, seed_everything
from t2fpv_bench.training.loop import StageSettings, TrainingFailed
from t2fpv_bench.training.profiles import Profile, deviation, resolve_profile
from t2fpv_bench.training.provenance import code_version, environment


def run_dir_name(imputer: str, corrector: str | None, predictor: str, profile: str,
                 seed: int) -> str:
    """``<imputer>-<corrector or none>-<predictor>-<profile>-seed<N>`` (names reduced to
    letters, digits, ``_``, ``.`` and ``+``)."""
    parts = [imputer, corrector or "none", predictor, profile]
    safe = [re.sub(r"[^A-Za-z0-9_.+]", "_", p) for p in parts]
    return "-".join(safe) + f"-seed{seed}"


def default_run_dir(config: RunConfig) -> Path:
    """Where a run writes when ``config.out`` is None (needs the plugins to be loadable)."""
    if config.out is not None:
        return Path(config.out)
    plugins = PluginSet.load(config)
    profile = _profile(config)
    return Path("runs") / _name(plugins, profile, config.seed)


def _profile(config: RunConfig) -> Profile:
    return resolve_profile(config.profile)


def _name(plugins: PluginSet, profile: Profile, seed: int) -> str:
    tokens = {kind: None if plugins.classes[kind] is None else
              identity_token(plugins.make(kind), plugins.defaults(kind))
              for kind in ("imputer", "corrector", "predictor")}
    return run_dir_name(tokens["imputer"], tokens["corrector"], tokens["predictor"],
                        profile.name, seed)


def run(config: RunConfig) -> dict[str, Any]:
    """Run (or resume) a benchmark run; return the result record (also in ``result.json``).

    A plugin failure raises :class:`TrainingFailed` after the record of the finished folds has
    been written with ``status: "failed"``.
    """
    profile = _profile(config)
    folds = list(dict.fromkeys(config.folds))
    bad = [f for f in folds if f not in FOLDS]
    if bad or not folds:
        raise RunError(f"unknown fold {', '.join(bad) or '(none)'}: expected some of "
                       f"{', '.join(FOLDS)}")
    configure_torch(config.threads)
    plugins = PluginSet.load(config)
    name = _name(plugins, profile, config.seed)
    run_dir = Path(config.out) if config.out is not None else Path("runs") / name
    check_output_dir(run_dir, "run directory")  # before the dataset build and any training
    run_dir.mkdir(parents=True, exist_ok=True)
    with run_lock(run_dir):
        return _run_locked(config, profile, folds, plugins, name, run_dir)


def _run_locked(config: RunConfig, profile: Profile, folds: list[str], plugins: PluginSet,
                name: str, run_dir: Path) -> dict[str, Any]:
    from t2fpv_bench.dataset.cache import open_dataset

    t_start = time.perf_counter()
    ds = open_dataset(config.dataset, config.raw, config.workers, config.progress)

    seed_everything(config.seed)
    probe = {kind: plugins.make(kind) for kind in ("imputer", "corrector", "predictor")}
    owner = stage_owner(probe["corrector"], probe["predictor"])
    spec = type(owner).training_spec
    settings = profile.stage_settings(spec, owner.name, "predictor", lr=config.lr)
    imp_settings = _imputer_settings(plugins, profile)
    deviations = {"predictor": deviation(StageSettings.from_spec(spec), settings)}
    if imp_settings is not None:
        imp_spec = plugins.classes["imputer"].training_spec
        deviations["imputer"] = deviation(StageSettings.from_spec(imp_spec), imp_settings)
    identity = {
        "schema_version": SCHEMA_VERSION,
        "plugins": {kind: describe(type(obj)) if obj is not None else None
                    for kind, obj in probe.items()},
        "plugin_config": {kind: obj.get_config() if obj is not None else None
                          for kind, obj in probe.items()},
        "profile": {**profile.to_dict(), "deviation": deviations},
        "training": {**settings.to_dict(), "k": K, "val_scenes": profile.max_val_scenes,
                     "declared": spec.to_dict(), "declared_by": plugin_label(owner)},
        "seed": int(config.seed),
        "device": config.device,
        "dataset": {"content_hash": ds.content_hash, "source": ds.source},
    }
    identity = plain(identity)
    fingerprint = content_sha256(identity)

    ident_path = run_dir / "run.json"
    if ident_path.exists():
        old = read_json(ident_path)
        if old.get("fingerprint") != fingerprint:
            raise RunError(
                f"{run_dir} holds a run with different settings (plugins, options, profile, "
                "seed or dataset); pass another --out or remove that directory"
            )
    else:
        write_json_atomic({"fingerprint": fingerprint, **identity}, ident_path)

    record = RunRecord(
        run=name, status="running", plugins=identity["plugins"],
        plugin_config=identity["plugin_config"],
        plugin_options={k: plugins.options[k] for k in plugins.options},
        profile=identity["profile"], training=identity["training"], seed=int(config.seed),
        device=config.device,
        dataset={**identity["dataset"], "format_version": ds.manifest.get("format_version"),
                 "builder_version": ds.manifest.get("builder_version")},
        code=code_version(), environment=environment(config.threads, config.device),
        folds_requested=folds,
    )
    runner = FoldRunner(plugins, ds, profile, settings, config.seed, run_dir, fingerprint,
                        config.progress, config.device)
    results: dict[str, FoldRecord] = {}
    for fold in FOLDS:  # keep finished folds from earlier invocations (other --folds)
        done = _finished_fold(run_dir, fold, fingerprint)
        if done is not None:
            results[fold] = done
    path = run_dir / "result.json"
    todo = [f for f in folds if f not in results]
    if todo and (config.progress or profile.name == "paper"):
        record.estimate = _estimate(plugins, ds, profile, todo, settings, imp_settings, config)
    try:
        for fold in folds:
            if fold in results:
                continue
            results[fold], stored = runner.run_fold(fold)
            write_json_atomic(stored, run_dir / "folds" / f"{fold}.json")
            if config.progress:
                r = results[fold]
                print(f"fold {fold}: minADE {r.test['min_ade']:.4f} minFDE "
                      f"{r.test['min_fde']:.4f} (best epoch {r.best_epoch}, "
                      f"{plural(r.num_agents, 'test agent')})", file=sys.stderr)
            record.set_folds(results, "running")
            write_record(record, path)
    except TrainingFailed as exc:
        record.set_folds(results, "failed")
        record.error = str(exc)
        write_record(record, path)
        raise
    missing = [f for f in folds if f not in results]
    record.set_folds(results, "complete" if not missing else "failed")
    if record.estimate is not None:
        record.estimate["actual_s"] = time.perf_counter() - t_start
    write_record(record, path)
    return record.to_dict()


def _imputer_settings(plugins: PluginSet, profile: Profile) -> StageSettings | None:
    """The imputer stage's settings under ``profile`` (None: the imputer does not train)."""
    imp = plugins.classes["imputer"]
    if imp is None or not is_torch_module_class(imp):
        return None
    return profile.stage_settings(imp.training_spec, imp.name, "imputer")


def _estimate(plugins: PluginSet, ds: Any, profile: Profile, folds: list[str],
              settings: StageSettings, imp_settings: StageSettings | None,
              config: RunConfig) -> dict[str, Any]:
    """The run's estimated time, printed (with a hint when it is long) when progress is on."""
    from t2fpv_bench.runs.estimate import estimate_run
    from t2fpv_bench.tables import format_duration

    est = estimate_run(plugins, ds, profile, folds, settings, imp_settings, config.device)
    if config.progress:
        device = f"{config.device}, {config.threads} thread{'s' if config.threads > 1 else ''}"
        print(f"estimated time: {format_duration(est['estimated_s'])} for "
              f"{plural(len(folds), 'fold')} on this machine ({device}; a training step "
              f"~{est['train_step_s']:.2f} s)", file=sys.stderr)
        if profile.name == "paper" and est["estimated_s"] > 3600:
            print("  the paper profile is the full reference budget; --profile quick gives "
                  "comparable numbers in a fraction of the time", file=sys.stderr)
    return est


def _finished_fold(run_dir: Path, fold: str, fingerprint: str) -> FoldRecord | None:
    path = run_dir / "folds" / f"{fold}.json"
    if not path.exists():
        return None
    rec = read_json(path)
    pred = run_dir / rec.get("predictions", "")
    if rec.get("fingerprint") != fingerprint or not pred.is_file():
        return None
    if sha256_file(pred) != rec.get("predictions_sha256"):
        return None
    return FoldRecord.from_dict(rec)
