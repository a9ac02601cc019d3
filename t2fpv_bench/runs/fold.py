"""One fold of a run: train (or resume) its stages, score the best epoch on the test split."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.api import plugin_label
from t2fpv_bench.arrays import is_torch_module, to_numpy
from t2fpv_bench.constants import OBS_LEN, K
from t2fpv_bench.dataset import seeded_scenes
from t2fpv_bench.dataset.npzio import write_npz
from t2fpv_bench.raw import cache_root, sha256_file
from t2fpv_bench.runs.plugins import PluginSet, describe, trainable
from t2fpv_bench.runs.record import FoldRecord
from t2fpv_bench.runs.stages import (
    check_predictions,
    guarded,
    train_corrector_alone,
    train_imputer,
    train_predictor,
    trains_separately,
)
from t2fpv_bench.training.checkpoint import seed_everything
from t2fpv_bench.training.loop import PluginFailure, StageSettings, TrainingFailed
from t2fpv_bench.training.profiles import Profile
from t2fpv_bench.weights import Weights, save_weights


class FoldRunner:
    """State shared by the folds of one run."""

    def __init__(self, plugins: PluginSet, ds: Any, profile: Profile, settings: StageSettings,
                 seed: int, run_dir: Path, fingerprint: str, progress: bool,
                 device: str = "cpu", eval_only: bool = False,
                 weights: dict[str, Weights] | None = None) -> None:
        self.plugins = plugins
        self.ds = ds
        self.profile = profile
        self.settings = settings
        self.seed = int(seed)
        self.run_dir = run_dir
        self.fingerprint = fingerprint
        self.progress = progress
        self.device = device
        self.eval_only = eval_only
        self.weights = weights or {}

    def run_fold(self, fold: str) -> tuple[FoldRecord, dict[str, Any]]:
        """Train (or resume) and test one fold; return its record and the ``folds/<fold>.json``
        dict (the record plus the run's fingerprint)."""
        from t2fpv_bench import metrics
        from t2fpv_bench.pipeline import impute_history, run_inference
        from t2fpv_bench.predictions import read_predictions, score_split, write_predictions

        given = self.weights.get(fold)
        seed_everything(self.seed)
        imputer = self._to_device(self.plugins.make("imputer"))
        imputer_stage = None
        if given is not None and "imputer" in given.plugins:
            given.load_into("imputer", imputer)
        elif trainable(imputer) and not self.eval_only:
            imputer_stage = train_imputer(self.ds, fold, self.profile, self.seed, imputer,
                                          cache_root(), self.progress, self.device)
        if is_torch_module(imputer):
            imputer.eval()

        seed_everything(self.seed)  # same start whether or not the imputer came from cache
        corrector = self._to_device(self.plugins.make("corrector"))
        predictor = self._to_device(self.plugins.make("predictor"))
        plugins = {"imputer": imputer, "corrector": corrector, "predictor": predictor}

        corrector_stage = None
        if trains_separately(corrector) and not self.eval_only:  # first, alone, then frozen
            corrector_stage = train_corrector_alone(
                self.ds, fold, self.profile, self.seed, imputer, corrector,
                self.run_dir / "checkpoints" / f"{fold}-corrector.pt", self.fingerprint,
                self.progress, self.device, freeze=True)
            seed_everything(self.seed)  # the predictor stage starts the same after a resume
        stage: dict[str, Any] = {"trained": False}
        if self.eval_only:
            if given is not None:
                given.check_kinds(plugins)
                for kind in ("corrector", "predictor"):
                    if kind in given.plugins:
                        given.load_into(kind, plugins[kind])
            stage = {"trained": False, "eval_only": True,
                     "weights": None if given is None else given.describe()}
        elif trainable(corrector) or trainable(predictor):
            result = train_predictor(
                self.ds, fold, self.profile, self.seed, self.settings, imputer, corrector,
                predictor, self.run_dir / "checkpoints" / f"{fold}.pt", self.fingerprint,
                self.progress, self.device)
            for module in (corrector, predictor):
                if trainable(module):
                    module.load_state_dict(result.best_state[plugin_label(module)])
            by_ade = self.settings.selection == "val_min_ade"
            stage = {"trained": True, "best_epoch": result.best_epoch,
                     "selection": self.settings.selection, "best_val_score": result.best_score,
                     "best_val_min_ade": result.best_score if by_ade else None,
                     "epochs": result.epoch_log, "train_time_s": result.train_time_s}
        if corrector_stage is not None:
            stage["corrector_stage"] = corrector_stage
        if not self.eval_only:
            stage.update(self._save_weights(fold, plugins, stage.get("best_epoch"),
                                            frozen=corrector_stage is not None))

        t0 = time.perf_counter()
        test = self.ds.split(fold, "test")
        subset = None
        if seeded_scenes(test.num_scenes, self.profile.max_test_scenes, self.seed) is not None:
            # the profile's fixed seeded subset (smoke); never ranked
            full = test
            test = full.scored({"scenes": self.profile.max_test_scenes, "seed": self.seed})
            subset = {"scenes": test.num_scenes, "agents": test.num_agents,
                      "of_scenes": full.num_scenes, "of_agents": full.num_agents,
                      "seed": self.seed}
        batch = test.scene_batch()
        arrays = test.arrays
        pred_rel = Path("predictions") / f"{fold}.npz"
        try:
            hist_after = np.empty((batch.num_agents, OBS_LEN, 2))
            pred = guarded(lambda: run_inference(batch, imputer, predictor, corrector, k=K,
                                                 seed=self.seed, progress=self.progress,
                                                 history_out=hist_after),
                           plugin_label(predictor))
            pred = check_predictions(pred, batch.num_agents, predictor)
            hist_before = hist_after if corrector is None else guarded(
                lambda: impute_history(batch, imputer), plugin_label(imputer))
        except PluginFailure as exc:
            raise TrainingFailed(f"{exc} (fold {fold}, test)") from None
        meta = {"dataset_hash": self.ds.content_hash, "fold": fold, "split": "test",
                "run": self.run_dir.name, "seed": self.seed, "profile": self.profile.name,
                "plugins": {k: describe(type(v)) for k, v in
                            (("imputer", imputer), ("corrector", corrector),
                             ("predictor", predictor)) if v is not None}}
        write_predictions(self.run_dir / pred_rel, test.agent_keys(), pred, metadata=meta)
        # the histories the predictor was given (and the imputer's, before a corrector), for
        # reports: float32 [A, 8, 2] in test-split row order
        write_npz(self.run_dir / "histories" / f"{fold}.npz",
                  {"imputed": to_numpy(hist_before).astype(np.float32),
                   "final": to_numpy(hist_after).astype(np.float32)})
        # score exactly what is stored, the way `t2fpv-bench evaluate` scores it
        summary = score_split(read_predictions(self.run_dir / pred_rel), None, test,
                              where=str(self.run_dir / pred_rel))
        record = FoldRecord(
            fold=fold,
            test=summary,
            history_error={
                "imputed": metrics.history_error(to_numpy(hist_before), arrays["gt_hist"],
                                                 arrays["valid"]),
                "final": metrics.history_error(to_numpy(hist_after), arrays["gt_hist"],
                                               arrays["valid"]),
            },
            num_agents=int(batch.num_agents),
            num_scenes=int(batch.num_scenes),
            best_epoch=stage.get("best_epoch"),
            training=stage,
            imputer_stage=imputer_stage,
            train_time_s=float(stage.get("train_time_s", 0.0))
            + float((corrector_stage or {}).get("train_time_s", 0.0)),
            test_time_s=time.perf_counter() - t0,
            predictions=pred_rel.as_posix(),
            predictions_sha256=sha256_file(self.run_dir / pred_rel),
            scored_subset=subset,
        )
        return record, {"fingerprint": self.fingerprint, **record.to_dict()}

    def _save_weights(self, fold: str, plugins: dict[str, Any], best_epoch: int | None,
                      frozen: bool = False) -> dict[str, Any]:
        """Write ``weights/<fold>.pt`` (every trained plugin, as tested; ``frozen``: the
        corrector too, trained separately and frozen); return the stage fields that name it
        (none when nothing was trained)."""
        trained = {kind: obj for kind, obj in plugins.items()
                   if trainable(obj) or (frozen and kind == "corrector")}
        if not trained:
            return {}
        rel = Path("weights") / f"{fold}.pt"
        save_weights(self.run_dir / rel, trained, fold, self.ds.content_hash,
                     {"run": self.run_dir.name, "seed": self.seed,
                      "profile": self.profile.name, "best_epoch": best_epoch,
                      "fingerprint": self.fingerprint})
        return {"weights_file": rel.as_posix(),
                "weights_sha256": sha256_file(self.run_dir / rel)}

    def _to_device(self, obj: Any) -> Any:
        if obj is not None and is_torch_module(obj) and self.device != "cpu":
            obj.to(self.device)
        return obj
