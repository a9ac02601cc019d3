"""Training-step speed and memory of the built-in models.

Run: ``python -m pytest benchmarks/bench_models.py --benchmark-only``

Targets (2-core CPU, torch's default thread count, a batch of 150 agents, K = 20):

* one SGNet-CVAE training step (forward, loss, backward, gradient clip 10, AdamW): median
  < 0.5 s;
* one CoFE + SGNet-CVAE step (summed losses, faithful CoFE): median < 0.6 s;
* peak resident memory of the process < 4 GiB.
"""

from __future__ import annotations

import resource

import pytest
import torch

from t2fpv_bench.correctors.cofe import CoFE
from t2fpv_bench.predictors.sgnet import SGNetPredictor
from t2fpv_bench.testing import filled_history, make_batch

AGENTS = 150
SGNET_TARGET_S = 0.5
COFE_SGNET_TARGET_S = 0.6
PEAK_RSS_BYTES = 4 * 1024**3


@pytest.fixture(scope="module")
def training_batch():
    batch = make_batch(num_scenes=30, agents_per_scene=AGENTS // 30, training=True, seed=1)
    assert batch.num_agents == AGENTS
    return batch.to_torch(), torch.as_tensor(filled_history(batch))


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def _run(benchmark, modules, step, target_s: float) -> None:
    params = [p for m in modules for p in m.parameters()]
    opt = torch.optim.AdamW(params, lr=1e-4, weight_decay=0.01)

    def one_step() -> float:
        opt.zero_grad(set_to_none=True)
        loss = step()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
        return loss.item()

    loss = benchmark.pedantic(one_step, rounds=9, iterations=1, warmup_rounds=2)
    assert torch.isfinite(torch.tensor(loss))
    median = benchmark.stats.stats.median
    benchmark.extra_info["threads"] = torch.get_num_threads()
    benchmark.extra_info["agents"] = AGENTS
    benchmark.extra_info["peak_rss_mib"] = _peak_rss_bytes() / 2**20
    assert median < target_s, f"median step {median:.3f} s, target < {target_s} s"
    assert _peak_rss_bytes() < PEAK_RSS_BYTES


def test_sgnet_training_step(benchmark, training_batch) -> None:
    batch, hist = training_batch
    torch.manual_seed(0)
    model = SGNetPredictor(k_train=20).train()
    _run(benchmark, [model], lambda: model.loss(batch, hist), SGNET_TARGET_S)


def test_cofe_sgnet_training_step(benchmark, training_batch) -> None:
    batch, hist = training_batch
    torch.manual_seed(0)
    cofe = CoFE(mode="faithful").train()
    model = SGNetPredictor(k_train=20).train()

    def step() -> torch.Tensor:
        c_loss, corrected = cofe.loss(batch, hist)
        return c_loss + model.loss(batch, corrected)

    _run(benchmark, [cofe, model], step, COFE_SGNET_TARGET_S)
