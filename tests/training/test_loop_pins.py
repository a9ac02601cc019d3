"""The training loop's gradient clipping and per-epoch reshuffle, tested directly (not only
through the pinned smoke numbers, which would miss them the day those are re-recorded)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from t2fpv_bench.training.loop import StageSettings, epoch_order, train_stage


def _stage(tmp_path: Path, module: torch.nn.Module, step, epochs: int = 1,
           clip: float | None = 10.0, num_scenes: int = 8, seed: int = 1):
    settings = StageSettings(epochs=epochs, lr=1e-3, grad_clip_norm=clip, batch_scenes=4)
    return train_stage({"probe": module}, num_scenes, step, lambda: 1.0, settings, seed,
                       tmp_path / f"ck-{seed}-{clip}.pt", "fp", "test", progress=False)


@pytest.mark.parametrize("clip, norm", [(10.0, 10.0), (None, 2000.0)])
def test_gradients_are_clipped_to_the_total_norm(tmp_path: Path, clip, norm) -> None:
    torch.manual_seed(0)
    module = torch.nn.Module()
    module.a = torch.nn.Parameter(torch.zeros(3))
    module.b = torch.nn.Parameter(torch.zeros(1))

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        # gradient 1000 on each of the 4 entries: total norm 2000
        return {"probe": 1000.0 * (module.a.sum() + module.b.sum())}

    _stage(tmp_path, module, step, clip=clip)
    grads = torch.cat([module.a.grad, module.b.grad])  # the last step's (clipped) gradient
    assert grads.norm().item() == pytest.approx(norm, rel=1e-6)
    assert torch.allclose(grads, grads[0].expand(4))  # scaled as a whole, not per entry


def test_every_epoch_reshuffles_the_scenes(tmp_path: Path) -> None:
    module = torch.nn.Linear(1, 1)
    seen: list[list[int]] = []

    def step(scenes: np.ndarray) -> dict[str, torch.Tensor]:
        seen.append([int(s) for s in scenes])
        return {"probe": module.weight.sum() * 0.0 + module.bias.sum()}

    _stage(tmp_path, module, step, epochs=3, num_scenes=8)
    orders = [sum(seen[i : i + 2], []) for i in (0, 2, 4)]  # 2 batches of 4 per epoch
    assert len(seen) == 6 and all(len(b) == 4 for b in seen)
    for order in orders:
        assert sorted(order) == list(range(8))  # every scene once per epoch
    assert orders[0] != list(range(8))  # shuffled
    assert len({tuple(o) for o in orders}) == 3  # a new order every epoch
    assert orders == [list(epoch_order(8, 1, e)) for e in range(3)]  # seeded
    seen.clear()
    _stage(tmp_path, module, step, epochs=3, num_scenes=8, seed=2)
    assert [sum(seen[i : i + 2], []) for i in (0, 2, 4)] != orders  # the seed decides
