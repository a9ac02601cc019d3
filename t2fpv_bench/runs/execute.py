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
from t2fpv_bench.runs.identity import claim_run_dir
from t2fpv_bench.runs.lock import run_lock
from t2fpv_bench.runs.plugins import (
    PluginSet,
    describe,
    identity_token,
    imputer_stage_settings,
    stage_owner,
)
from t2fpv_bench.runs.record import SCHEMA_VERSION, FoldRecord, RunRecord, write_record
from t2fpv_bench.tables import plural
from t2fpv_bench.training.checkpoint import configure_torch, seed_everything
from t2fpv_bench.training.loop import StageSettings, TrainingFailed
from t2fpv_bench.training.profiles import Profile, deviation, resolve_profile
from t2fpv_bench.training.provenance import code_version, environment
from t2fpv_bench.weights import Weights, weights_by_fold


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
    plugins = _plugins(config, _given_weights(config, list(config.folds)))
    profile = _profile(config)
    return Path("runs") / _name(plugins, profile, config.seed, _eval_only(config))


def _eval_only(config: RunConfig) -> bool:
    return bool(config.eval_only or config.weights is not None)


def _given_weights(config: RunConfig, folds: list[str]) -> dict[str, Weights] | None:
    return None if config.weights is None else weights_by_fold(config.weights, folds)


def _plugins(config: RunConfig, given: dict[str, Weights] | None) -> PluginSet:
    """The run's plugins; with weights, each torch plugin the weights hold is built with the
    configuration saved there (options given as well must agree with it)."""
    plugins = PluginSet.load(config)
    if not given:
        return plugins
    options = {kind: dict(plugins.options[kind]) for kind in plugins.options}
    for kind in options:
        saved = {w.fold: w.config(kind) for w in given.values() if w.config(kind) is not None}
        if not saved:
            continue
        first_fold, config_ = next(iter(saved.items()))
        for fold, other in saved.items():
            if plain(other) != plain(config_):
                raise RunError(f"the {kind} weights of folds {first_fold} and {fold} hold "
                               "different configurations; one run has one configuration")
        clash = sorted(k for k, v in options[kind].items()
                       if k not in config_ or plain(config_[k]) != plain(v))
        if clash:
            raise RunError(f"--{kind}-opt {', '.join(clash)}: the {kind} weights were saved "
                           f"with {', '.join(f'{k}={config_.get(k)!r}' for k in clash)}; "
                           "leave the option out (the saved configuration is used)")
        options[kind] = dict(config_)
    names = {kind: getattr(config, kind) for kind in ("imputer", "corrector", "predictor")}
    return PluginSet.from_names(names, options)


def _profile(config: RunConfig) -> Profile:
    return resolve_profile(config.profile)


def _name(plugins: PluginSet, profile: Profile, seed: int, eval_only: bool = False) -> str:
    tokens = {kind: None if plugins.classes[kind] is None else
              identity_token(plugins.make(kind), plugins.defaults(kind))
              for kind in ("imputer", "corrector", "predictor")}
    return run_dir_name(tokens["imputer"], tokens["corrector"], tokens["predictor"],
                        "eval" if eval_only else profile.name, seed)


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
    given = _given_weights(config, folds)  # read and checked before any file is written
    plugins = _plugins(config, given)
    device = run_device(config.device, plugins)
    if given is not None:
        probe = {kind: plugins.make(kind) for kind in ("imputer", "corrector", "predictor")}
        for w in given.values():
            w.check_kinds(probe)
            for kind in w.plugins:
                w.load_into(kind, probe[kind])
    name = _name(plugins, profile, config.seed, _eval_only(config))
    run_dir = Path(config.out) if config.out is not None else Path("runs") / name
    check_output_dir(run_dir, "run directory")  # before the dataset build and any training
    with run_lock(run_dir):  # creates run_dir; removes it again if nothing was written
        return _run_locked(config, profile, folds, plugins, name, run_dir, device, given)


def run_device(requested: str, plugins: PluginSet) -> str:
    """The device a run trains and tests on, and records: ``requested`` when one of its plugins
    is a torch module, else ``"cpu"`` (nothing else runs anywhere but on the CPU).  A CUDA
    device that torch cannot see is a :class:`RunError` (one line)."""
    if requested == "cpu" or not any(cls is not None and is_torch_module_class(cls)
                                     for cls in plugins.classes.values()):
        return "cpu"
    import torch

    if not torch.cuda.is_available():
        why = ("a CPU-only build" if torch.version.cuda is None
               else f"built for CUDA {torch.version.cuda}, but no GPU is visible")
        raise RunError(f"--device {requested}: CUDA is not available here (torch "
                       f"{torch.__version__} is {why}); use --device cpu")
    return requested


def _run_locked(config: RunConfig, profile: Profile, folds: list[str], plugins: PluginSet,
                name: str, run_dir: Path, device: str,
                given: dict[str, Weights] | None) -> dict[str, Any]:
    from t2fpv_bench.dataset.cache import open_dataset

    t_start = time.perf_counter()
    ds = open_dataset(config.dataset, config.raw, config.workers, config.progress)

    seed_everything(config.seed)
    probe = {kind: plugins.make(kind) for kind in ("imputer", "corrector", "predictor")}
    owner = stage_owner(probe["corrector"], probe["predictor"])
    spec = type(owner).training_spec
    settings = profile.stage_settings(spec, owner.name, "predictor", lr=config.lr)
    imp_settings = imputer_stage_settings(plugins.classes["imputer"], profile)
    # the profile's own deviation from the reference (an explicit --lr is in training.lr)
    deviations = {"predictor": deviation(StageSettings.from_spec(spec),
                                         profile.stage_settings(spec, owner.name, "predictor"))}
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
                     "declared": spec.to_dict(), "declared_by": plugin_label(owner),
                     # only on eval-only runs, so that other runs keep their fingerprints
                     **({"eval_only": True, "weights": given is not None}
                        if _eval_only(config) else {})},
        "seed": int(config.seed),
        "device": device,
        "dataset": {"content_hash": ds.content_hash, "source": ds.source},
    }
    identity = plain(identity)
    fingerprint = content_sha256(identity)

    claim_run_dir(run_dir, identity, fingerprint)

    record = RunRecord(
        run=name, status="running", plugins=identity["plugins"],
        plugin_config=identity["plugin_config"],
        plugin_options={k: plugins.options[k] for k in plugins.options},
        profile=identity["profile"], training=identity["training"], seed=int(config.seed),
        device=device,
        dataset={**identity["dataset"], "format_version": ds.manifest.get("format_version"),
                 "builder_version": ds.manifest.get("builder_version")},
        code=code_version(), environment=environment(config.threads, device),
        folds_requested=folds,
    )
    runner = FoldRunner(plugins, ds, profile, settings, config.seed, run_dir, fingerprint,
                        config.progress, device, eval_only=_eval_only(config), weights=given)
    results: dict[str, FoldRecord] = {}
    for fold in FOLDS:  # keep finished folds from earlier invocations (other --folds)
        done = _finished_fold(run_dir, fold, fingerprint)
        if done is not None and (given is None or fold not in given
                                 or _weights_sha(done) == given[fold].sha256):
            results[fold] = done
    path = run_dir / "result.json"
    todo = [f for f in folds if f not in results]
    if todo and not _eval_only(config) and (config.progress or profile.name == "paper"):
        record.estimate = _estimate(plugins, ds, profile, todo, settings, config, device)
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


def _estimate(plugins: PluginSet, ds: Any, profile: Profile, folds: list[str],
              settings: StageSettings, config: RunConfig, device: str) -> dict[str, Any]:
    """The run's estimated time, printed (with a hint when it is long) when progress is on."""
    from t2fpv_bench.runs.estimate import announce_estimate

    return announce_estimate(plugins, ds, profile, folds, settings, device, config.threads,
                             config.progress)


def _weights_sha(record: FoldRecord) -> str | None:
    weights = record.training.get("weights")
    return weights.get("sha256") if isinstance(weights, dict) else None


def _finished_fold(run_dir: Path, fold: str, fingerprint: str) -> FoldRecord | None:
    path = run_dir / "folds" / f"{fold}.json"
    if not path.exists():
        return None
    try:
        rec = read_json(path)
    except (OSError, ValueError):  # damaged (or nested too deep): the fold runs again
        return None
    if not isinstance(rec, dict):
        return None
    pred = run_dir / str(rec.get("predictions", ""))
    if rec.get("fingerprint") != fingerprint or not pred.is_file():
        return None
    if sha256_file(pred) != rec.get("predictions_sha256"):
        return None
    return FoldRecord.from_dict(rec)
