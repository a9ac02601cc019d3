"""Inference pipeline: order, chunking, seeds, numpy <-> torch, errors naming the plugin."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from t2fpv_bench.api import Corrector, Imputer, Predictor
from t2fpv_bench.batch import SceneBatch, TrainingBatch
from t2fpv_bench.errors import PluginError
from t2fpv_bench.imputers import LinearImputer, SmoothImputer, holt_smooth
from t2fpv_bench.interp import fill_linear
from t2fpv_bench.pipeline import chunk_seed, impute_history, run_inference
from t2fpv_bench.testing import make_batch


def _batch(num_scenes: int = 7, seed: int = 0) -> TrainingBatch:
    return make_batch(num_scenes, (1, 4), 0.4, seed=seed, training=True)


class CVPredictor(Predictor):
    """Constant velocity from the last two history points, plus seeded noise per sample."""

    name = "test-cv"

    def __init__(self, noise: float = 0.0) -> None:
        self.noise = noise
        self.seeds: list[int] = []
        self.histories: list[np.ndarray] = []

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Any:
        assert type(batch) is SceneBatch and isinstance(history, np.ndarray)
        self.seeds.append(seed)
        self.histories.append(history.copy())
        vel = history[:, -1] - history[:, -2]
        steps = np.arange(1, 13)[None, :, None]
        fut = history[:, -1][:, None] + vel[:, None] * steps
        noise = np.random.default_rng(seed).normal(size=(len(history), k, 12, 2)) * self.noise
        return fut[:, None] + noise


class AddOnMissing(Corrector):
    """Adds a constant to the missing points (a stand-in for CoFE)."""

    name = "test-add"

    def correct(self, batch: SceneBatch, history: Any) -> Any:
        return history + 0.5 * (~batch.valid)[..., None]


def test_matches_direct_computation_and_drops_gt() -> None:
    batch = _batch()
    pred = run_inference(batch, LinearImputer(), CVPredictor(), k=3, batch_scenes=2)
    h = fill_linear(batch.obs, batch.valid)
    expected = h[:, -1][:, None] + (h[:, -1] - h[:, -2])[:, None] * np.arange(1, 13)[None, :, None]
    assert pred.shape == (batch.num_agents, 3, 12, 2) and pred.dtype == np.float32
    for j in range(3):
        np.testing.assert_allclose(pred[:, j], expected, rtol=1e-6, atol=1e-5)


def test_order_imputer_corrector_postprocess_predictor() -> None:
    batch = _batch()
    predictor = CVPredictor()
    run_inference(batch, SmoothImputer(), predictor, corrector=AddOnMissing(), k=1,
                  batch_scenes=1000)
    filled = fill_linear(batch.obs, batch.valid) + 0.5 * (~batch.valid)[..., None]
    np.testing.assert_allclose(predictor.histories[0], holt_smooth(filled), atol=1e-12)
    hist = impute_history(batch, SmoothImputer(), AddOnMissing(), batch_scenes=3)
    np.testing.assert_allclose(hist, holt_smooth(filled), atol=1e-12)


def test_history_out_and_stopping_before_postprocess() -> None:
    batch = _batch()
    filled = fill_linear(batch.obs, batch.valid) + 0.5 * (~batch.valid)[..., None]
    seen = np.full((batch.num_agents, 8, 2), np.nan)
    run_inference(batch, SmoothImputer(), CVPredictor(), corrector=AddOnMissing(), k=1,
                  batch_scenes=2, history_out=seen)
    np.testing.assert_allclose(seen, holt_smooth(filled), atol=1e-12)
    raw = impute_history(batch, SmoothImputer(), AddOnMissing(), postprocess=False)
    np.testing.assert_allclose(raw, filled, atol=1e-12)


def test_chunk_seeds_and_determinism() -> None:
    batch = _batch(num_scenes=9)
    p1 = CVPredictor(noise=1.0)
    a = run_inference(batch, LinearImputer(), p1, k=4, seed=5, batch_scenes=4)
    assert p1.seeds == [chunk_seed(5, 0), chunk_seed(5, 1), chunk_seed(5, 2)]
    assert len(set(p1.seeds)) == 3
    b = run_inference(batch, LinearImputer(), CVPredictor(noise=1.0), k=4, seed=5, batch_scenes=4)
    assert a.tobytes() == b.tobytes()
    c = run_inference(batch, LinearImputer(), CVPredictor(noise=1.0), k=4, seed=6, batch_scenes=4)
    assert not np.allclose(a, c)
    # without noise the chunking does not matter
    d1 = run_inference(batch, LinearImputer(), CVPredictor(), k=2, batch_scenes=1)
    d2 = run_inference(batch, LinearImputer(), CVPredictor(), k=2, batch_scenes=100)
    np.testing.assert_array_equal(d1, d2)


class TorchPredictor(torch.nn.Module, Predictor):
    """A torch plugin: checks it is called with tensors, in eval mode, without grad."""

    name = "test-torch"

    def __init__(self) -> None:
        torch.nn.Module.__init__(self)
        self.scale = torch.nn.Parameter(torch.ones(()))
        self.calls = 0

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Any:
        assert isinstance(history, torch.Tensor) and history.dtype == torch.float32
        assert isinstance(batch.valid, torch.Tensor) and not self.training
        assert not torch.is_grad_enabled()
        self.calls += 1
        noise = torch.randn(history.shape[0], k, 12, 2)  # global RNG, seeded by the pipeline
        return history[:, -1][:, None, None] * self.scale + noise


def test_torch_plugin_conversion_eval_and_rng() -> None:
    batch = _batch()
    model = TorchPredictor()
    model.train()
    state = torch.random.get_rng_state()
    a = run_inference(batch, LinearImputer(), model, k=2, seed=1, batch_scenes=3)
    assert torch.equal(torch.random.get_rng_state(), state)  # caller's RNG untouched
    assert model.training and model.calls == 3  # training flag restored
    b = run_inference(batch, LinearImputer(), model, k=2, seed=1, batch_scenes=3)
    assert a.tobytes() == b.tobytes()
    h = fill_linear(batch.obs, batch.valid)
    assert np.abs(a.mean(axis=(1, 2)) - h[:, -1]).max() < 3.0


class Raising(Imputer):
    name = "test-raising"

    def impute(self, batch: SceneBatch) -> Any:
        raise RuntimeError("boom")


class NaNPredictor(CVPredictor):
    name = "test-nan"

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Any:
        out = super().predict(batch, history, k, seed)
        out[2, 0, 0, 0] = np.nan
        return out


class ShortPredictor(CVPredictor):
    name = "test-short"

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Any:
        return super().predict(batch, history, k, seed)[:, :, :8]


class Oracle(Imputer):
    name = "test-oracle"

    def impute(self, batch: SceneBatch) -> Any:
        return batch.gt_hist


@pytest.mark.parametrize(
    ("imputer", "predictor", "pattern"),
    [
        (Raising(), CVPredictor(), r"imputer 'test-raising' .*impute\(\): RuntimeError: boom"),
        (LinearImputer(), NaNPredictor(), r"predictor 'test-nan' .*NaN or Inf for 1 of"),
        (LinearImputer(), ShortPredictor(), r"predictor 'test-short' .*shape .*expected"),
        (Oracle(), CVPredictor(), r"imputer 'test-oracle' .*gt_hist is ground truth"),
    ],
)
def test_plugin_errors_name_the_plugin(imputer: Imputer, predictor: Predictor, pattern: str):
    with pytest.raises(PluginError, match=pattern) as exc:
        run_inference(_batch(), imputer, predictor, k=2)
    assert "\n" not in str(exc.value)


def test_fills_given_out_array() -> None:
    batch = _batch()
    out = np.zeros((batch.num_agents, 2, 12, 2), np.float32)
    got = run_inference(batch, LinearImputer(), CVPredictor(), k=2, out=out)
    assert got is out
    np.testing.assert_array_equal(out, run_inference(batch, LinearImputer(), CVPredictor(), k=2))
    with pytest.raises(ValueError):
        run_inference(batch, LinearImputer(), CVPredictor(), k=3, out=out)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        run_inference(_batch(), LinearImputer(), CVPredictor(), k=0)
    with pytest.raises(ValueError):
        run_inference(_batch(), LinearImputer(), CVPredictor(), batch_scenes=0)


class _ModePredictor(torch.nn.Module, Predictor):
    """Records whether autograd is off and inference mode on while it predicts."""

    name = "test-mode"

    def __init__(self) -> None:
        super().__init__()
        self.gain = torch.nn.Parameter(torch.ones(()))
        self.modes: list[tuple[bool, bool, bool]] = []

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Any:
        self.modes.append((torch.is_grad_enabled(), torch.is_inference_mode_enabled(),
                           self.training))
        return (history[:, -1:, None] * self.gain).expand(-1, k, 12, -1)


def test_torch_plugins_predict_in_eval_and_inference_mode() -> None:
    model = _ModePredictor().train()
    pred = run_inference(_batch(), LinearImputer(), model, k=2, batch_scenes=3)
    assert pred.shape[1:] == (2, 12, 2) and len(model.modes) == 3
    assert set(model.modes) == {(False, True, False)}
    assert model.training  # the caller's flag is restored
