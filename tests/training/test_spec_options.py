"""What ported recipes declare in TrainingSpec reaches the loop: SGD with momentum, the batch
size in scenes, the selection metric; the learning rate's warm-up and cosine decay per step."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from t2fpv_bench.api import TrainingSpec
from t2fpv_bench.runs.stages import validation_loss
from t2fpv_bench.training.loop import StageSettings, train_stage


class _W(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(()))


def _train(module: torch.nn.Module, settings: StageSettings, tmp_path, num_scenes: int = 32,
           step=None, val=lambda: 0.5):
    step = step or (lambda scenes: {"w": (module.w - 2.0) ** 2})
    return train_stage({"w": module}, num_scenes, step, val, settings, seed=0,
                       checkpoint=tmp_path / "ck.pt", fingerprint="f", where="test",
                       progress=False)


def test_sgd_with_momentum_takes_the_hand_computed_steps(tmp_path) -> None:
    spec = TrainingSpec(optimizer="SGD", momentum=0.9, lr=0.1, weight_decay=0.0, epochs=2)
    module = _W()
    _train(module, StageSettings.from_spec(spec, max_train_batches=1), tmp_path)
    # loss (w - 2)^2 from w = 1: grad -2 -> v -2, w 1.2; grad -1.6 -> v -3.4, w 1.54
    assert float(module.w.detach()) == pytest.approx(1.54, abs=1e-6)
    with pytest.raises(ValueError, match="momentum"):
        TrainingSpec(optimizer="AdamW", momentum=0.9)


def test_batches_follow_the_declared_batch_size(tmp_path) -> None:
    spec = TrainingSpec(lr=1e-3, epochs=1, batch_scenes=5)
    module = _W()
    sizes: list[int] = []

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        sizes.append(len(scenes))
        return {"w": (module.w - 2.0) ** 2}

    result = _train(module, StageSettings.from_spec(spec), tmp_path, num_scenes=12, step=step)
    assert sizes == [5, 5, 2] and result.epoch_log[0]["batches"] == 3
    assert StageSettings.from_spec(spec, batch_scenes=4).batch_scenes == 4


def test_warmup_then_cosine_per_optimiser_step(tmp_path, monkeypatch) -> None:
    settings = StageSettings(epochs=2, lr=1.0, weight_decay=0.0, max_train_batches=2,
                             lr_decay="cosine", warmup_steps=2)
    seen: list[float] = []

    class Recording(torch.optim.AdamW):
        def step(self, *a, **k):  # type: ignore[override]
            seen.append(self.param_groups[0]["lr"])
            return super().step(*a, **k)

    monkeypatch.setattr(torch.optim, "AdamW", Recording)
    result = _train(_W(), settings, tmp_path, num_scenes=64)
    # 4 steps: warm-up 1/2, 2/2 of the peak; then half a cosine over the remaining 2 steps
    assert seen == pytest.approx([0.5, 1.0, 1.0, 0.5])
    assert [e["lr"] for e in result.epoch_log] == pytest.approx([0.5, 1.0])
    assert [e["steps"] for e in result.epoch_log] == [2, 4]
    # the reference shape (step decay, no warm-up) is unchanged: one rate per epoch
    ref = StageSettings(epochs=3, lr=1.0, lr_schedule=((2, 0.1),))
    assert [ref.lr_at(s, e, 6) for s, e in ((0, 1), (1, 1), (2, 2), (5, 3))] == \
        pytest.approx([1.0, 1.0, 0.1, 0.1])


def test_validation_loss_is_the_scene_weighted_mean_without_gradients() -> None:
    module = _W()
    module.train()
    calls = []

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        calls.append((module.training, torch.is_grad_enabled(), list(scenes)))
        # per batch: the mean of the scene numbers, plus a second plugin's constant loss
        return {"a": torch.tensor(float(np.mean(scenes))), "b": torch.tensor(1.0)}

    value = validation_loss({"w": module}, step, num_scenes=5, batch_scenes=2)
    # batches [0,1] -> 0.5, [2,3] -> 2.5, [4] -> 4.0 (+1 each), weighted by 2, 2, 1 scenes
    assert value == pytest.approx(((1.5 * 2) + (3.5 * 2) + (5.0 * 1)) / 5)
    assert [c[2] for c in calls] == [[0, 1], [2, 3], [4]]
    assert all(not training and not grad for training, grad, _ in calls)
    assert math.isfinite(value)
