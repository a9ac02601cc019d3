"""Resuming a training stage: the RNG states come back (so a plugin that draws random numbers
in training continues the same stream), and a checkpoint of another configuration is refused."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
import torch

from t2fpv_bench.training.checkpoint import CheckpointError, load_checkpoint, seed_everything
from t2fpv_bench.training.loop import StageSettings, train_stage

SETTINGS = StageSettings(epochs=3, lr=0.1, batch_scenes=2, grad_clip_norm=None)
SCENES = 4  # 2 batches an epoch


class Noisy(torch.nn.Module):
    """Fits two weights to targets drawn afresh every step from torch's, numpy's and Python's
    global generators (as dropout, sampled latents or noise augmentation do)."""

    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(3))

    def loss(self) -> torch.Tensor:
        target = torch.cat([torch.randn(1), torch.tensor([np.random.normal(),
                                                          random.gauss(0.0, 1.0)])])
        return ((self.w - target) ** 2).sum()


class Stop(Exception):
    """Stands in for the process being killed after a checkpoint was written."""


def _stage(ckpt: Path, fingerprint: str = "cfg", stop_at_step: int | None = None
           ) -> tuple[Noisy, object]:
    seed_everything(0)  # what every (re)started run does first
    model = Noisy()
    steps = {"n": 0}

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        steps["n"] += 1
        if stop_at_step is not None and steps["n"] == stop_at_step:
            raise Stop
        return {"noisy": model.loss()}

    def score() -> float:
        return float(model.w.detach().abs().sum())

    result = train_stage({"noisy": model}, SCENES, step, score,
                         SETTINGS, seed=0, checkpoint=ckpt, fingerprint=fingerprint,
                         where="fold eth", progress=False)
    return model, result


def _log(result: object) -> list[tuple[int, float, float]]:
    return [(e["epoch"], e["train_loss"], e["val_score"]) for e in result.epoch_log]


def test_resume_continues_the_random_streams(tmp_path: Path) -> None:
    straight_model, straight = _stage(tmp_path / "straight.pt")
    ckpt = tmp_path / "killed.pt"
    with pytest.raises(Stop):
        _stage(ckpt, stop_at_step=3)  # dies at the first step of epoch 2
    assert load_checkpoint(ckpt)["epoch"] == 1
    resumed_model, resumed = _stage(ckpt)
    assert _log(resumed) == _log(straight)
    assert torch.equal(resumed_model.w, straight_model.w)


def test_checkpoint_of_another_configuration_is_refused_and_kept(tmp_path: Path) -> None:
    ckpt = tmp_path / "fold.pt"
    with pytest.raises(Stop):
        _stage(ckpt, fingerprint="cfg-a", stop_at_step=3)
    before = ckpt.read_bytes()
    with pytest.raises(CheckpointError) as exc:
        _stage(ckpt, fingerprint="cfg-b")
    assert str(exc.value) == (f"{ckpt}: checkpoint belongs to a different configuration; "
                              "remove it (or use another --out) to start again")
    assert ckpt.read_bytes() == before  # nothing overwritten or lost
    model, result = _stage(ckpt, fingerprint="cfg-a")  # its own configuration still resumes
    assert [e["epoch"] for e in result.epoch_log] == [1, 2, 3]
