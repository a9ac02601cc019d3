"""Conformance kit: synthetic batches, passing plugins, and each deliberately broken plugin
failing with a message naming the check it broke."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pytest
import torch
from t2fpv_example.cv import ConstantVelocityPredictor
from t2fpv_example.rts import KalmanRTSImputer

from t2fpv_bench.api import Corrector, Imputer, Predictor
from t2fpv_bench.batch import PRED_LEN, SceneBatch, TrainingBatch, scene_rows
from t2fpv_bench.constants import OBS_LEN
from t2fpv_bench.imputers.linear import linear_fill
from t2fpv_bench.testing import (
    CHECK_NAMES,
    ConformanceError,
    check_corrector,
    check_imputer,
    check_predictor,
    iter_checks,
    make_batch,
    parametrize_with_checks,
    replace_scenes,
    run_checks,
)
from t2fpv_bench.testing.subject import _expect_layout_independent, _Subject

# ------------------------------------------------------------------------------- make_batch


def test_make_batch_is_realistic_and_shaped_like_the_dataset() -> None:
    batch = make_batch(50, (1, 6), 0.4, seed=3, training=True)
    assert isinstance(batch, TrainingBatch)
    a = batch.num_agents
    assert batch.obs.shape == (a, 8, 2) and batch.obs.dtype == np.float32
    assert batch.valid.dtype == bool and batch.heading.shape == (a, 8)
    assert batch.gt_fut.shape == (a, 12, 2) and batch.scene_start.dtype == np.int64
    ego = batch.scene_start[:-1]
    assert batch.is_ego[ego].all() and batch.is_ego.sum() == batch.num_scenes
    assert batch.valid[batch.is_ego].all()
    np.testing.assert_array_equal(batch.obs[batch.is_ego], batch.gt_hist[batch.is_ego])
    assert (batch.valid.sum(axis=1) >= 3).all()
    assert np.isnan(batch.obs[~batch.valid]).all() and np.isfinite(batch.obs[batch.valid]).all()
    assert np.isnan(batch.heading[~batch.valid]).all()
    det = ~batch.is_ego
    miss = 1 - batch.valid[det].mean()
    assert 0.25 < miss < 0.45  # about missing_rate, less the forced minimum of 3 points
    err = np.linalg.norm(batch.obs - batch.gt_hist, axis=-1)[batch.valid & det[:, None]]
    assert 0.1 < np.mean(err) < 0.3  # detection noise ~0.15 m per axis
    full = np.concatenate([batch.gt_hist, batch.gt_fut], axis=1)
    speed = np.linalg.norm(np.diff(full, axis=1), axis=-1).mean(axis=1) / 0.4
    assert 1.0 < np.median(speed) < 1.6 and speed.max() < 2.5  # walking pace, m/s


def test_make_batch_is_seeded_and_missing_rate_one_leaves_three_points() -> None:
    a, b = make_batch(4, 3, 0.3, seed=9), make_batch(4, 3, 0.3, seed=9)
    np.testing.assert_array_equal(a.obs, b.obs)
    np.testing.assert_array_equal(a.valid, b.valid)
    c = make_batch(4, 3, 0.3, seed=10)
    assert not np.allclose(np.nan_to_num(c.obs), np.nan_to_num(a.obs))
    three = make_batch(5, 4, 1.0, seed=1)
    counts = three.valid.sum(axis=1)
    assert (counts[~three.is_ego] == 3).all() and (counts[three.is_ego] == 8).all()
    ego_only = make_batch(3, 1, 0.5, seed=2)
    assert ego_only.is_ego.all() and ego_only.num_scenes == 3
    with pytest.raises(ValueError):
        make_batch(2, 0)


# ------------------------------------------------------------------- plugins that conform


def test_example_and_builtin_plugins_pass() -> None:
    check_imputer(KalmanRTSImputer)
    check_imputer(KalmanRTSImputer(keeps_observed=False, measurement_std=0.5))
    check_predictor(ConstantVelocityPredictor)
    check_predictor(ConstantVelocityPredictor(angle_std_deg=0.0, velocity_steps=3))


class TorchCorrector(torch.nn.Module, Corrector):
    """A small trainable corrector: learned residual on missing, non-ego points only."""

    name = "tiny-corr"
    version = "0.1"
    api_version = 1
    keeps_observed = True
    keeps_ego = True

    def __init__(self, hidden: int = 8) -> None:
        super().__init__()
        self.hidden = hidden
        self.net = torch.nn.Sequential(torch.nn.Linear(16, hidden), torch.nn.Tanh(),
                                       torch.nn.Linear(hidden, 16))

    def correct(self, batch: SceneBatch, history: Any) -> Any:
        flat = (history - history[:, -1:]).reshape(-1, 16)
        out = history + 0.1 * self.net(flat).reshape(-1, 8, 2)
        keep = batch.valid[..., None] | batch.is_ego[:, None, None]
        return torch.where(keep, history, out)

    def loss(self, batch: TrainingBatch, history: Any) -> tuple[Any, Any]:
        corrected = self.correct(batch, history)
        return ((corrected - batch.gt_hist) ** 2).mean(), corrected


class TorchPredictor(torch.nn.Module, Predictor):
    """A small trainable predictor: velocity + learned noise decoder, seeded generator."""

    name = "tiny-pred"
    version = "0.1"
    api_version = 1

    def __init__(self, latent: int = 4) -> None:
        super().__init__()
        self.latent = latent
        self.dec = torch.nn.Linear(latent + 2, 2)

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Any:
        gen = torch.Generator().manual_seed(seed)
        z = torch.randn(history.shape[0], k, self.latent, generator=gen)
        vel = (history[:, -1] - history[:, -2])[:, None].expand(-1, k, -1)
        step = vel + 0.05 * self.dec(torch.cat([z, vel], dim=-1))
        t = torch.arange(1, PRED_LEN + 1, dtype=history.dtype)[None, None, :, None]
        return history[:, -1, None, None, :] + t * step[:, :, None, :]

    def loss(self, batch: TrainingBatch, history: Any) -> Any:
        return ((self.predict(batch, history, 1)[:, 0] - batch.gt_fut) ** 2).mean()


def test_torch_plugins_pass_and_get_tensors() -> None:
    seen: list[type] = []

    class Recording(TorchPredictor):
        name = "tiny-pred"

        def predict(self, batch, history, k=20, seed=0):
            seen.append(type(history))
            assert isinstance(batch.obs, torch.Tensor)
            # inference calls run in eval mode without autograd; only loss() (the
            # training_spec check) calls it in training mode
            assert not self.training and not torch.is_grad_enabled() or self._in_loss
            return super().predict(batch, history, k, seed)

        _in_loss = False

        def loss(self, batch, history):
            self._in_loss = True
            try:
                return super().loss(batch, history)
            finally:
                self._in_loss = False

    check_corrector(TorchCorrector)
    check_predictor(Recording)
    assert seen and all(t is torch.Tensor for t in seen)


@parametrize_with_checks([KalmanRTSImputer, ConstantVelocityPredictor, TorchCorrector])
def test_parametrized_checks(check) -> None:
    check()


def test_checks_are_yielded_individually_by_name() -> None:
    names = [c.name for c in iter_checks(KalmanRTSImputer)]
    assert names == list(CHECK_NAMES["imputer"])
    assert {"keeps_observed", "scene_permutation", "no_ground_truth", "three_valid_points",
            "ego_only_scenes", "deterministic", "no_input_mutation"} <= set(names)
    assert "absolute_positions" in CHECK_NAMES["predictor"]
    assert "keeps_ego" in CHECK_NAMES["corrector"]
    ids = [c.id for c in iter_checks(ConstantVelocityPredictor)]
    assert ids[0] == "cv-metadata"


# ------------------------------------------------------------------- deliberately broken


class _Base(Imputer):
    name = "broken"
    version = "0"
    api_version = 1

    def impute(self, batch):
        return linear_fill(batch)


class WrongShape(_Base):
    def impute(self, batch):
        return linear_fill(batch)[:, :7]


class LeavesNaN(_Base):
    keeps_observed = True

    def impute(self, batch):
        return np.asarray(batch.obs, dtype=np.float64)  # missing points stay NaN


class IntegerOutput(_Base):
    def impute(self, batch):
        return np.round(linear_fill(batch)).astype(np.int64)


class MutatesInput(_Base):
    def impute(self, batch):
        obs = batch.obs
        obs[~batch.valid] = 0.0  # writes into the batch
        return linear_fill(batch)


class ReadsGroundTruth(_Base):
    def impute(self, batch):
        return np.array(batch.gt_hist)


class UsesTrainingBatchTruth(_Base):
    """Never touches a SceneBatch's ground truth, but uses a TrainingBatch's."""

    def impute(self, batch):
        if isinstance(batch, TrainingBatch):
            return np.array(batch.gt_hist, dtype=np.float64)
        return linear_fill(batch)


class PeeksAtGroundTruth(_Base):
    """Uses the ground truth whenever it happens to be there (an oracle leak in waiting)."""

    def impute(self, batch):
        gt = getattr(batch, "gt_hist", None)
        return np.array(gt, dtype=np.float64) if gt is not None else linear_fill(batch)


class ProbesForGroundTruth(_Base):
    def impute(self, batch):
        hasattr(batch, "gt_fut")
        return linear_fill(batch)


class NonDeterministic(_Base):
    keeps_observed = False

    def impute(self, batch):
        filled = linear_fill(batch)
        return filled + np.random.default_rng().normal(0, 0.01, filled.shape)


class BatchMeanDependent(_Base):
    """Centres on the mean of the whole batch: not permutation-invariant per scene."""

    keeps_observed = False

    def impute(self, batch):
        filled = linear_fill(batch)
        weights = np.linspace(1.0, 2.0, filled.shape[0])[:, None, None]
        return filled + 0.01 * (filled * weights).mean(axis=0, keepdims=True)


class ClaimsToKeepButSmooths(_Base):
    keeps_observed = True

    def impute(self, batch):
        filled = linear_fill(batch)
        out = filled.copy()
        out[:, 1:-1] = (filled[:, :-2] + filled[:, 1:-1] + filled[:, 2:]) / 3
        return out


class FutureApi(_Base):
    api_version = 2


class BadConfig(_Base):
    def __init__(self, width: int = 3) -> None:
        self.w = width * 2  # stored under another name: get_config cannot round-trip

    def get_config(self):
        return {"width": self.w}


class NoName(_Base):
    name = ""


class InheritsApiVersion(Imputer):
    name = "inherits"
    version = "1"

    def impute(self, batch):
        return linear_fill(batch)


BROKEN_IMPUTERS = [
    (WrongShape, "output_shape", "expected (.*, 8, 2)"),
    (LeavesNaN, "output_finite", "NaN/Inf"),
    (IntegerOutput, "output_dtype", "expected a float type"),
    (MutatesInput, "no_input_mutation", "modified batch.obs in place"),
    (ReadsGroundTruth, "no_ground_truth", "read batch.gt_hist at inference"),
    (UsesTrainingBatchTruth, "no_ground_truth", "output changed when the batch carried"),
    (PeeksAtGroundTruth, "no_ground_truth", "tried to read \\['gt_hist'\\]"),
    (ProbesForGroundTruth, "no_ground_truth", "tried to read \\['gt_fut'\\]"),
    (NonDeterministic, "deterministic", "two calls on the same batch gave different outputs"),
    (BatchMeanDependent, "scene_permutation", "permuting the scenes"),
    (ClaimsToKeepButSmooths, "keeps_observed", "valid \\(observed\\) points changed"),
    (FutureApi, "metadata", "api_version is 2"),
    (BadConfig, "config_roundtrip", "expected \\{'width': 6\\}"),
    (NoName, "metadata", "must set `name`"),
    (InheritsApiVersion, "metadata", "must declare `api_version` itself"),
]


@pytest.mark.parametrize(("plugin", "check", "pattern"), BROKEN_IMPUTERS,
                         ids=[c.__name__ for c, _, _ in BROKEN_IMPUTERS])
def test_broken_imputer_fails_the_named_check(plugin, check, pattern) -> None:
    (target,) = [c for c in iter_checks(plugin) if c.name == check]
    with pytest.raises(ConformanceError, match=f"^{check}: .*{pattern}") as info:
        target()
    assert isinstance(info.value, AssertionError) and info.value.check == check
    # and check_imputer stops at some failing check
    with pytest.raises(ConformanceError):
        check_imputer(plugin)


def test_batch_mean_plugin_also_fails_scene_independence() -> None:
    results = {r.name: r for r in run_checks(BatchMeanDependent)}
    assert not results["scene_permutation"].passed
    assert not results["scene_independence"].passed
    assert results["output_shape"].passed and results["output_finite"].passed


class _PBase(Predictor):
    name = "pbroken"
    version = "0"
    api_version = 1

    def predict(self, batch, history, k=20, seed=0):
        return ConstantVelocityPredictor().predict(batch, history, k, seed)


class Displacements(_PBase):
    def predict(self, batch, history, k=20, seed=0):
        return super().predict(batch, history, k, seed) - np.asarray(history)[:, -1, None, None]


class IgnoresK(_PBase):
    def predict(self, batch, history, k=20, seed=0):
        return super().predict(batch, history, 20, seed)


class UnseededPredictor(_PBase):
    def predict(self, batch, history, k=20, seed=0):
        return super().predict(batch, history, k, int(np.random.default_rng().integers(1 << 30)))


class MutatesHistory(_PBase):
    def predict(self, batch, history, k=20, seed=0):
        out = super().predict(batch, history, k, seed)
        history -= history[:, -1:]
        return out


class CheatsWithFuture(_PBase):
    def predict(self, batch, history, k=20, seed=0):
        fut = getattr(batch, "gt_fut", None)
        if fut is None:
            return super().predict(batch, history, k, seed)
        return np.repeat(np.asarray(fut)[:, None], k, axis=1)


class FirstSceneAnchor(_PBase):
    """Shifts every prediction by the first row of the batch: depends on scene order."""

    def predict(self, batch, history, k=20, seed=0):
        out = super().predict(batch, history, k, seed)
        h = np.asarray(history)
        return out + 0.2 * (h[0, -1] - h[0, 0])


class NaNForEgoOnly(_PBase):
    def predict(self, batch, history, k=20, seed=0):
        out = super().predict(batch, history, k, seed)
        if np.asarray(batch.is_ego).all():
            out = out * np.nan
        return out


class TorchReturnsNumpy(torch.nn.Module, _PBase):
    def predict(self, batch, history, k=20, seed=0):
        return super().predict(batch, history.numpy(), k, seed)

    def loss(self, batch, history):
        return torch.zeros(())


BROKEN_PREDICTORS = [
    (Displacements, "absolute_positions", "absolute world positions"),
    (IgnoresK, "output_shape", "for k=3"),
    (UnseededPredictor, "deterministic", "same seed gave different samples"),
    (MutatesHistory, "no_input_mutation", "modified the history"),
    (CheatsWithFuture, "no_ground_truth", "tried to read \\['gt_fut'\\]"),
    (FirstSceneAnchor, "scene_permutation", "mean prediction"),
    (NaNForEgoOnly, "ego_only_scenes", "NaN/Inf"),
    (TorchReturnsNumpy, "output_shape", "must return a torch tensor"),
]


@pytest.mark.parametrize(("plugin", "check", "pattern"), BROKEN_PREDICTORS,
                         ids=[c.__name__ for c, _, _ in BROKEN_PREDICTORS])
def test_broken_predictor_fails_the_named_check(plugin, check, pattern) -> None:
    (target,) = [c for c in iter_checks(plugin) if c.name == check]
    with pytest.raises(ConformanceError, match=f"^{check}: .*{pattern}"):
        target()


def test_stochastic_but_equivariant_predictor_passes_permutation_checks() -> None:
    # cv draws its noise per row, so permuting rows changes the samples, yet it conforms
    results = {r.name: r for r in run_checks(ConstantVelocityPredictor(angle_std_deg=40.0))}
    assert results["scene_permutation"].passed, results["scene_permutation"].message
    assert results["scene_independence"].passed, results["scene_independence"].message


class _StepPredictor(torch.nn.Module, Predictor):
    """Constant-step futures from ``_step(history)`` [A, 2], plus seeded noise."""

    def predict(self, batch, history, k=20, seed=0):
        gen = torch.Generator().manual_seed(seed)
        z = torch.randn(history.shape[0], k, 1, 2, generator=gen) * self.spread
        t = torch.arange(1, PRED_LEN + 1, dtype=history.dtype)[None, None, :, None]
        return history[:, -1, None, None] + t * (self._step(history)[:, None, None] + z)

    def loss(self, batch, history):
        t = torch.arange(1, PRED_LEN + 1, dtype=history.dtype)[None, :, None]
        fut = history[:, -1, None] + t * self._step(history)[:, None]
        return ((fut - batch.gt_fut) ** 2).mean()


class WholeBatchGraph(_StepPredictor):
    """Social-STGCNN style, with the bug: one graph over every row of the batch, scene
    boundaries ignored, so a scene's neighbours include the other scenes' pedestrians."""

    name = "whole-batch-graph"
    version = "0"
    api_version = 1

    def __init__(self, spread: float = 0.3) -> None:
        super().__init__()
        self.spread = spread
        self.social = torch.nn.Parameter(torch.tensor(0.5))

    def _step(self, history):
        last, vel = history[:, -1], history[:, -1] - history[:, -2]
        adj = 1.0 / (1.0 + torch.cdist(last, last))             # [A, A]: the whole batch
        pooled = adj @ vel / adj.sum(dim=1, keepdim=True)
        return vel + self.social * (pooled - vel)


class BatchStatsNorm(_StepPredictor):
    """With the bug: BatchNorm without running statistics normalises by the statistics of the
    batch it is given, at inference too."""

    name = "batch-stats-norm"
    version = "0"
    api_version = 1

    def __init__(self, spread: float = 0.3) -> None:
        super().__init__()
        self.spread = spread
        self.norm = torch.nn.BatchNorm1d(2 * (OBS_LEN - 1), track_running_stats=False)
        self.head = torch.nn.Linear(2 * (OBS_LEN - 1), 2)

    def _step(self, history):
        disp = history[:, 1:] - history[:, :-1]
        return disp[:, -1] + 0.1 * self.head(self.norm(disp.flatten(1)))

# Two ways a predictor leaks across scenes that a statistical comparison lets through: their
# leak (0.3-1.2 m) is within 6 standard errors of 128 samples, yet it is a leak.
LEAKY_PREDICTORS = [WholeBatchGraph, BatchStatsNorm]


@pytest.mark.parametrize("plugin", LEAKY_PREDICTORS, ids=lambda c: c.__name__)
def test_leaky_predictor_fails_exactly_scene_independence(plugin) -> None:
    results = run_checks(plugin)
    failed = {r.name: r.message for r in results if not r.passed}
    assert list(failed) == ["scene_independence"], failed
    assert failed["scene_independence"].startswith("changing the other scenes of the batch")
    # the sample-mean comparison alone (the check before it became exact) passes them
    subject = _Subject.factory(plugin)()
    batch = make_batch(6, (1, 5), 0.35, seed=10)
    _expect_layout_independent(subject, "predictor", batch, np.array([4, 1]),
                               "scene_independence", "predicting scenes 4 and 1 on their own")


def test_replace_scenes_keeps_the_layout_and_the_kept_scenes_only() -> None:
    batch = make_batch(6, (1, 5), 0.35, seed=10, training=True)
    other = replace_scenes(batch, [4, 1], seed=3, missing_rate=0.35)
    assert isinstance(other, TrainingBatch)
    np.testing.assert_array_equal(other.scene_start, batch.scene_start)
    np.testing.assert_array_equal(other.is_ego, batch.is_ego)
    kept, _ = scene_rows(batch.scene_start, [4, 1])
    rest = np.setdiff1d(np.arange(batch.num_agents), kept)
    for name in ("obs", "valid", "heading", "gt_hist", "gt_fut"):
        mine, theirs = np.asarray(getattr(batch, name)), np.asarray(getattr(other, name))
        np.testing.assert_array_equal(theirs[kept], mine[kept])
        assert not np.array_equal(theirs[rest], mine[rest], equal_nan=True), name
    assert other.valid[other.is_ego].all() and (other.valid.sum(axis=1) >= 3).all()
    plain = replace_scenes(batch.inference(), [0], seed=3)
    assert type(plain) is SceneBatch


class ChangesEgo(torch.nn.Module, Corrector):
    name = "ego-changer"
    version = "0"
    api_version = 1
    keeps_observed = False
    keeps_ego = True

    def correct(self, batch, history):
        return history + 0.1

    def loss(self, batch, history):
        return torch.zeros(()), history


class ChangesObserved(ChangesEgo):
    keeps_observed = True
    keeps_ego = False

    def correct(self, batch, history):
        return torch.where(batch.is_ego[:, None, None], history, history + 0.1)


class CorrectorMutates(ChangesEgo):
    keeps_ego = False

    def correct(self, batch, history):
        history.add_(0.1)
        return history.clone()


@pytest.mark.parametrize(("plugin", "check", "pattern"), [
    (ChangesEgo, "keeps_ego", "ego rows changed"),
    (ChangesObserved, "keeps_observed", "valid \\(observed\\) points changed"),
    (CorrectorMutates, "no_input_mutation", "modified the history"),
])
def test_broken_corrector_fails_the_named_check(plugin, check, pattern) -> None:
    (target,) = [c for c in iter_checks(plugin) if c.name == check]
    with pytest.raises(ConformanceError, match=f"^{check}: .*{pattern}"):
        target()
    results = {r.name: r for r in run_checks(plugin)}
    assert not results[check].passed
    assert results["output_shape"].passed


def test_an_instance_is_checked_as_configured() -> None:
    class Configurable(_Base):
        keeps_observed: ClassVar[bool] = True

        def __init__(self, jitter: float = 0.0) -> None:
            self.jitter = jitter

        def impute(self, batch):
            return linear_fill(batch) + self.jitter

    check_imputer(Configurable)
    with pytest.raises(ConformanceError, match="^keeps_observed: "):
        check_imputer(Configurable(jitter=0.5))
