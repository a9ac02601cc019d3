"""Training-step speed and memory of the built-in models.

Run: ``python -m pytest benchmarks/bench_models.py --benchmark-only``

Targets (2-core CPU, torch's default thread count, a batch of 150 agents, K = 20):

* one SGNet-CVAE training step (forward, loss, backward, gradient clip 10, AdamW): median
  < 0.5 s;
* one CoFE + SGNet-CVAE step (summed losses, faithful CoFE): median < 0.6 s;
* one VRNN step: median < 0.15 s; one A-VRNN step: median < 0.25 s;
* peak resident memory of the process < 4 GiB.

``test_training_flops`` counts the floating-point operations of one training step of SGNet, VRNN
and A-VRNN (``torch.utils.flop_counter``: matrix products only, forward and backward) and prints
each model's achieved GFLOP/s beside the float32 matmul rate this CPU reaches (a 512 x 512
``torch.mm``), so the distance to what the machine can do is visible.  Run it with ``-s``.  It
runs on one torch thread and times in process CPU time, as ``bench_inference.py`` does (the
machine is shared: wall time charges the long steps for other processes' time slices).
"""

from __future__ import annotations

import resource
import statistics
import time

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from t2fpv_bench.correctors.cofe import CoFE
from t2fpv_bench.predictors.avrnn import AVRNNPredictor
from t2fpv_bench.predictors.sgnet import SGNetPredictor
from t2fpv_bench.predictors.vrnn import VRNNPredictor
from t2fpv_bench.testing import filled_history, make_batch

AGENTS = 150
SGNET_TARGET_S = 0.5
COFE_SGNET_TARGET_S = 0.6
VRNN_TARGET_S = 0.15
AVRNN_TARGET_S = 0.25
MATMUL_SIZE = 512
PEAK_RSS_BYTES = 4 * 1024**3


@pytest.fixture(scope="module")
def training_batch():
    batch = make_batch(num_scenes=30, agents_per_scene=AGENTS // 30, training=True, seed=1)
    assert batch.num_agents == AGENTS
    return batch.to_torch(), torch.as_tensor(filled_history(batch))


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def _training_step(modules, step):
    """One optimiser step (forward, loss, backward, clip 10, AdamW) as a callable."""
    params = [p for m in modules for p in m.parameters()]
    opt = torch.optim.AdamW(params, lr=1e-4, weight_decay=0.01)

    def one_step() -> float:
        opt.zero_grad(set_to_none=True)
        loss = step()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
        return loss.item()

    return one_step


def _run(benchmark, modules, step, target_s: float) -> None:
    one_step = _training_step(modules, step)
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


def test_vrnn_training_step(benchmark, training_batch) -> None:
    batch, hist = training_batch
    torch.manual_seed(0)
    model = VRNNPredictor().train()
    _run(benchmark, [model], lambda: model.loss(batch, hist), VRNN_TARGET_S)


def test_avrnn_training_step(benchmark, training_batch) -> None:
    batch, hist = training_batch
    torch.manual_seed(0)
    model = AVRNNPredictor().train()
    _run(benchmark, [model], lambda: model.loss(batch, hist), AVRNN_TARGET_S)


def _median_seconds(fn, rounds: int = 7, warmup: int = 2) -> float:
    """Median process CPU time of ``fn``."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(rounds):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return statistics.median(times)


def _matmul_operands():
    gen = torch.Generator().manual_seed(0)
    a = torch.randn(MATMUL_SIZE, MATMUL_SIZE, generator=gen)
    b = torch.randn(MATMUL_SIZE, MATMUL_SIZE, generator=gen)
    return a, b, torch.empty(MATMUL_SIZE, MATMUL_SIZE)


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.benchmark(timer=time.process_time)
def test_training_flops(benchmark, training_batch, capsys, one_thread) -> None:
    """FLOPs of one training step per model and the GFLOP/s achieved, beside the float32 rate of
    a square matmul (the benchmarked function), one thread, CPU time."""
    batch, hist = training_batch
    a, b, out = _matmul_operands()
    benchmark.pedantic(lambda: torch.mm(a, b, out=out), rounds=50, iterations=1, warmup_rounds=2)
    peak = 2 * MATMUL_SIZE**3 / benchmark.stats.stats.median / 1e9
    benchmark.extra_info["matmul_gflops"] = peak
    rows = []
    for cls in (SGNetPredictor, VRNNPredictor, AVRNNPredictor):
        torch.manual_seed(0)
        model = cls().train()
        one_step = _training_step([model], lambda m=model: m.loss(batch, hist))
        counter = FlopCounterMode(display=False)
        with counter:
            one_step()
        flops = counter.get_total_flops()
        assert flops > 0
        seconds = _median_seconds(one_step)
        rows.append((cls.name, flops / 1e9, seconds, flops / seconds / 1e9))
        benchmark.extra_info[f"{cls.name}_gflop_per_step"] = flops / 1e9
        benchmark.extra_info[f"{cls.name}_gflops"] = flops / seconds / 1e9
    with capsys.disabled():
        print(f"\n{torch.get_num_threads()} thread(s), {AGENTS} agents; float32 "
              f"{MATMUL_SIZE}x{MATMUL_SIZE} mm: {peak:.1f} GFLOP/s")
        print(f"{'model':8} {'GFLOP/step':>11} {'step (s)':>9} {'GFLOP/s':>8} {'of mm':>6}")
        for name, gflop, seconds, rate in rows:
            print(f"{name:8} {gflop:11.3f} {seconds:9.4f} {rate:8.2f} {rate / peak:6.1%}")
