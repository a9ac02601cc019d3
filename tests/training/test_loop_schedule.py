"""The loop follows a plugin's declared TrainingSpec: lr steps (scaled to the profile's budget),
the first selectable epoch, the epoch hook."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from t2fpv_bench.api import Predictor, TrainingSpec
from t2fpv_bench.training.loop import StageSettings, train_stage


class _Probe(torch.nn.Module, Predictor):
    name = "probe"
    version = "0"
    api_version = 1

    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(()))
        self.hooks: list[tuple[int, int]] = []

    def on_epoch_start(self, epoch: int, epochs: int) -> None:
        self.hooks.append((epoch, epochs))


def test_spec_scaling_and_lr_at() -> None:
    spec = TrainingSpec(optimizer="Adam", lr=1e-3, weight_decay=0.0, epochs=50,
                        lr_schedule=((25, 0.1),), select_from=33)
    assert spec.lr_at(24) == pytest.approx(1e-3) and spec.lr_at(25) == pytest.approx(1e-4)
    assert spec.scale_epoch(25, 50) == 25 and spec.scale_epoch(33, 5) == 4
    assert spec.scale_epoch(1, 5) == 1 and spec.scale_epoch(50, 5) == 5
    s = StageSettings.from_spec(spec, 5)
    assert s.lr_schedule == ((3, 0.1),) and s.select_from == 4 and s.optimizer == "Adam"
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainingSpec(lr_schedule=((0, 0.1),))
    with pytest.raises(ValueError, match="optimizer"):
        TrainingSpec(optimizer="RMSprop")


def test_loop_applies_schedule_hook_and_selection_window(tmp_path, monkeypatch) -> None:
    module = _Probe()
    lrs: list[float] = []
    made: list[torch.optim.Optimizer] = []

    class Recording(torch.optim.AdamW):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(torch.optim, "AdamW", Recording)
    scores = iter([0.1, 0.5, 0.4, 0.3])  # epoch 1 is best, but not selectable

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        lrs.append(made[0].param_groups[0]["lr"])
        return {"probe": (module.w - 2.0) ** 2}

    spec = TrainingSpec(lr=0.01, epochs=4, lr_schedule=((2, 0.5), (4, 0.1)), select_from=2)
    settings = StageSettings.from_spec(spec, max_train_batches=1)
    result = train_stage({"probe": module}, 32, step, lambda: next(scores), settings, seed=0,
                         checkpoint=tmp_path / "ck.pt", fingerprint="f", where="test",
                         progress=False)
    assert [round(x, 6) for x in lrs] == [0.01, 0.005, 0.005, 0.001]
    assert module.hooks == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert result.best_epoch == 4 and math.isclose(result.best_score, 0.3)
