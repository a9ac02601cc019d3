"""How long a run will take, from a few timed training steps and inference chunks.

Before the first fold trains, one training step of the corrector + predictor stage (and of a
trainable imputer's stage, and of a corrector that trains in a stage of its own first, whose
validation imputes and corrects) is timed on a real batch of the first fold, on copies of the
plugins (the run itself is unaffected: every fold reseeds and builds its plugins anew), and
so is inference of a chunk of validation scenes.  Both take scenes spread evenly over their
split, and both times are divided by the agents they held: the cost of a step and of scoring
grows with the agents, and the splits differ in agents per scene by up to 4x (univ's test
split 8.2, its train and val splits 2.2; the first scenes of a split are not typical either).
The estimate scales the per-agent times by the agents of every fold's train batches (the
profile's epochs and batch cap), validation scenes (its cap) and test split.  A cost that grows
faster than the agents (A-VRNN's attention within a scene) is taken as linear.
"""

from __future__ import annotations

import copy
import math
import time
from typing import Any

import numpy as np
import torch

from t2fpv_bench.api import plugin_label
from t2fpv_bench.constants import K
from t2fpv_bench.runs.plugins import PluginSet, trainable
from t2fpv_bench.runs.stages import trains_separately
from t2fpv_bench.training.loop import StageSettings
from t2fpv_bench.training.profiles import Profile

#: Timed repetitions of a training step and scenes of the timed inference chunk.
STEPS, INFER_SCENES = 3, 64


def _time(fn: Any, repeat: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def _step_time(modules: list[torch.nn.Module], loss_fn: Any) -> float:
    params = [p for m in modules for p in m.parameters() if p.requires_grad]
    if not params:
        return 0.0
    opt = torch.optim.AdamW(params, lr=1e-9)

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        loss_fn().backward()
        opt.step()

    return _time(step, STEPS)


def fold_seconds(sizes: dict[str, tuple[int, int]], max_val_scenes: int | None,
                 settings: StageSettings | None, step_s: float,
                 imputer_settings: StageSettings | None, imputer_step_s: float,
                 infer_s: float,
                 corrector: tuple[StageSettings, float, float] | None = None) -> float:
    """Estimated seconds of one fold: every epoch of each trained stage (the agents of its
    train batches, the batches capped by ``max_train_batches``, at ``step_s`` an agent, then
    the agents of the validation scenes, capped by ``max_val_scenes``, at ``infer_s`` an
    agent), then the complete test split's agents.  ``sizes``: ``(scenes, agents)`` per split;
    a capped part of a split holds its share of the agents.  A stage whose settings are None
    does not train.  ``corrector``: a corrector trained in a stage of its own first
    (``(settings, step_s, val_s)`` per agent, validated by imputing and correcting)."""
    (train_scenes, train_agents), (val_scenes, val_agents) = sizes["train"], sizes["val"]
    val_used = min(val_scenes, max_val_scenes or val_scenes)
    val_share = val_agents * val_used / max(val_scenes, 1)
    seconds = sizes["test"][1] * infer_s
    stages = [(settings, step_s, infer_s), (imputer_settings, imputer_step_s, infer_s),
              corrector or (None, 0.0, 0.0)]
    for s, per_step, per_val in stages:
        if s is None:
            continue
        batches = math.ceil(train_scenes / s.batch_scenes)
        used = batches if s.max_train_batches is None else min(batches, s.max_train_batches)
        trained = train_agents * used / max(batches, 1)
        seconds += s.epochs * (trained * per_step + val_share * per_val)
    return seconds


def spread(n: int, total: int) -> np.ndarray:
    """``min(n, total)`` scene indices spread evenly over ``range(total)``, ascending."""
    if total <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.linspace(0, total - 1, min(n, total)).round().astype(np.int64))


def estimate_run(plugins: PluginSet, ds: Any, profile: Profile, folds: list[str],
                 settings: StageSettings, imputer_settings: StageSettings | None,
                 device: str = "cpu") -> dict[str, Any]:
    """Estimated seconds of a run (and its parts) on this machine.  Without a predictor
    (``impute``) the stage is the corrector's and inference is imputing [and correcting]."""
    from t2fpv_bench.pipeline import impute_history, run_inference

    with torch.random.fork_rng():
        torch.manual_seed(0)
        np_state = np.random.get_state()
        imputer = plugins.make("imputer")
        corrector = plugins.make("corrector")
        predictor = plugins.make("predictor")
        np.random.set_state(np_state)
        train = ds.split(folds[0], "train")
        tb = train.training_batch()
        scenes = spread(settings.batch_scenes, tb.num_scenes)
        batch = tb.to_torch().select_scenes(scenes)
        agents = max(batch.num_agents, 1)
        imp_step = 0.0
        if trainable(imputer):
            imp = copy.deepcopy(imputer).train()
            imp_step = _step_time([imp], lambda: imp.loss(batch))
            imputer.eval()
        hist = torch.as_tensor(impute_history(tb.inference().select_scenes(scenes), imputer),
                               dtype=torch.float32)
        separate = trains_separately(corrector)  # its own stage first, then frozen
        stage = [m for m in (corrector, predictor) if trainable(m) and not (
            separate and m is corrector)]
        for m in stage:
            m.train()

        def stage_loss() -> torch.Tensor:
            total = torch.zeros(())
            h = hist
            if trainable(corrector) and not separate:
                loss, h = corrector.loss(batch, h)
                total = total + loss
            if trainable(predictor):
                total = total + predictor.loss(batch, h)
            return total

        step = _step_time(stage, stage_loss) if stage else 0.0
        val = ds.split(folds[0], "val").training_batch().inference()
        chunk = val.select_scenes(spread(INFER_SCENES, val.num_scenes))
        chunk_agents = max(chunk.num_agents, 1)
        if predictor is None:
            infer = _time(lambda: impute_history(chunk, imputer, corrector), 1) / chunk_agents
        else:
            infer = _time(lambda: run_inference(chunk, imputer, predictor, corrector, k=K),
                          1) / chunk_agents
        corr_stage = None
        if separate:
            alone = copy.deepcopy(corrector).train()
            corr_stage = (
                profile.stage_settings(type(corrector).training_spec, type(corrector).name),
                _step_time([alone], lambda: alone.loss(batch, hist)[0]),
                _time(lambda: impute_history(chunk, imputer, corrector), 1) / chunk_agents)

    per_fold = {}
    for fold in folds:
        sizes = {split: (sp.num_scenes, sp.num_agents) for split in ("train", "val", "test")
                 for sp in [ds.split(fold, split)]}
        per_fold[fold] = fold_seconds(
            sizes, profile.max_val_scenes, settings if stage else None, step / agents,
            imputer_settings if imp_step else None, imp_step / agents, infer,
            None if corr_stage is None else (corr_stage[0], corr_stage[1] / agents,
                                             corr_stage[2]))
    total = sum(per_fold.values())
    return {"estimated_s": total, "per_fold_s": per_fold, "train_step_s": step,
            "train_step_agents": batch.num_agents,
            "corrector_step_s": corr_stage[1] if corr_stage else 0.0,
            "imputer_step_s": imp_step, "inference_s_per_agent": infer, "device": device,
            "profile": profile.name, "plugins": {k: plugin_label(v) for k, v in
                                                 (("imputer", imputer),
                                                  ("predictor", predictor)) if v is not None}}


def announce_estimate(plugins: PluginSet, ds: Any, profile: Profile, folds: list[str],
                      settings: StageSettings, device: str, threads: int,
                      progress: bool) -> dict[str, Any]:
    """:func:`estimate_run` (the imputer stage with the profile's settings for it), timed on
    the run's ``threads`` torch threads (this process's count is restored after); with
    ``progress`` the estimate is printed to stderr, with a hint when a ``paper`` run is long."""
    import sys

    from t2fpv_bench.runs.plugins import imputer_stage_settings
    from t2fpv_bench.tables import format_duration, plural

    imp_settings = imputer_stage_settings(plugins.classes["imputer"], profile)
    before = torch.get_num_threads()
    torch.set_num_threads(int(threads))  # a grid's parent process has torch's default count
    try:
        est = estimate_run(plugins, ds, profile, folds, settings, imp_settings, device)
    finally:
        torch.set_num_threads(before)
    if progress:
        where = f"{device}, {threads} thread{'s' if threads > 1 else ''}"
        print(f"estimated time: {format_duration(est['estimated_s'])} for "
              f"{plural(len(folds), 'fold')} on this machine ({where}; a training step of "
              f"{plural(est['train_step_agents'], 'agent')} ~{est['train_step_s']:.2f} s" + (
                  f"; the corrector's own stage ~{est['corrector_step_s']:.2f} s a step"
                  if est["corrector_step_s"] else "") + ")", file=sys.stderr)
        if profile.name == "paper" and est["estimated_s"] > 3600:
            print("  the paper profile is the full reference budget; --profile quick gives "
                  "comparable numbers in a fraction of the time", file=sys.stderr)
    return est


def estimate_grid(configs: list[tuple[Any, list[str]]], ds: Any) -> dict[str, Any]:
    """Estimated seconds of the runs ``(RunConfig, folds still to run)`` of a grid, each as
    :func:`estimate_run` estimates the run (its plugins, profile and stage settings as ``run``
    builds them; runs that differ only in their seed are timed once).  An imputer stage shared
    by several runs is counted in each, so ``estimated_s`` is an upper bound; ``per_run_s``
    holds each run's share, in the order of ``configs``."""
    from t2fpv_bench.runs.plugins import stage_owner
    from t2fpv_bench.training.profiles import resolve_profile

    timed: dict[str, dict[str, float]] = {}
    per_run: list[float] = []
    for config, folds in configs:
        if not folds:
            per_run.append(0.0)
            continue
        key = repr((config.imputer, config.corrector, config.predictor,
                    *(config.options(k) for k in ("imputer", "corrector", "predictor")),
                    config.profile, config.lr, config.device, list(config.folds)))
        if key not in timed:
            profile = resolve_profile(config.profile)
            plugins = PluginSet.load(config)
            owner = stage_owner(plugins.make("corrector"), plugins.make("predictor"))
            settings = profile.stage_settings(type(owner).training_spec, owner.name,
                                              "predictor", lr=config.lr)
            timed[key] = announce_estimate(plugins, ds, profile, list(config.folds), settings,
                                           config.device, config.threads,
                                           progress=False)["per_fold_s"]
        per_run.append(sum(timed[key][f] for f in folds))
    return {"estimated_s": sum(per_run), "runs_timed": len(timed), "per_run_s": per_run}
