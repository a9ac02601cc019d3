"""Training-step speed and memory of the built-in models.

Run: ``python -m pytest benchmarks/bench_models.py --benchmark-only``

Targets (2-core CPU, torch's default thread count, a batch of 150 agents, K = 20):

* one SGNet-CVAE training step (forward, loss, backward, gradient clip 10, AdamW): median
  < 0.5 s;
* one CoFE + SGNet-CVAE step (summed losses, faithful CoFE): median < 0.6 s;
* one VRNN step: median < 0.15 s; one A-VRNN step: median < 0.25 s;
* peak resident memory of the process < 4 GiB.

``test_training_flops`` counts the floating-point operations of one training step of SGNet, VRNN
and A-VRNN (``flops.count_flops``: matrix products only, in-place ones included, forward and
backward; checked against the products torch's profiler records) and prints
each model's achieved GFLOP/s beside the float32 matmul rate this CPU reaches (a 512 x 512
``torch.mm``), so the distance to what the machine can do is visible.  Run it with ``-s``.  It
runs on one torch thread and times in process CPU time, as ``bench_inference.py`` does (the
machine is shared: wall time charges the long steps for other processes' time slices).  VRNN
and A-VRNN also run as the commit in :data:`BASES` had them (``basecode.py``; rows
``<model>[base]``, the same weights), with the speed-up of today's step over that one (the
rows alternate, a round of each in turn, so that both see the same load), and every row gives
its share of the matmul rate measured right after it too (``mm near``).
"""

from __future__ import annotations

import resource
import statistics
import time

import pytest
import torch
from basecode import base_class
from flops import count_flops, product_flops, profiled_products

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
#: The commit before the VRNNs' training-step work (the base rows of ``test_training_flops``).
BASES = {"vrnn": "62aa1e5", "avrnn": "62aa1e5"}
TODAY = {"vrnn": VRNNPredictor, "avrnn": AVRNNPredictor}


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


def _matmul_gflops(a, b, out, rounds: int = 20) -> float:
    return 2 * MATMUL_SIZE**3 / _median_seconds(lambda: torch.mm(a, b, out=out), rounds) / 1e9


@pytest.mark.benchmark(timer=time.process_time)
def test_training_flops(benchmark, training_batch, capsys, one_thread) -> None:
    """FLOPs of one training step per model and the GFLOP/s achieved, beside the float32 rate of
    a square matmul (the benchmarked function), one thread, CPU time."""
    batch, hist = training_batch
    a, b, out = _matmul_operands()
    benchmark.pedantic(lambda: torch.mm(a, b, out=out), rounds=50, iterations=1, warmup_rounds=2)
    peak = 2 * MATMUL_SIZE**3 / benchmark.stats.stats.median / 1e9
    benchmark.extra_info["matmul_gflops"] = peak
    cases: list[tuple[str, type, str | None]] = [("sgnet", SGNetPredictor, None)]
    for name, cls in TODAY.items():
        cases += [(f"{name}[base]", base_class(name, BASES[name]), name), (name, cls, None)]
    steps, flops = {}, {}
    for label, cls, now_of in cases:
        torch.manual_seed(0)
        model = cls().train()
        if now_of is not None:  # the base row runs today's initial weights
            torch.manual_seed(0)
            model.load_state_dict(TODAY[now_of]().state_dict())
        steps[label] = _training_step([model], lambda m=model: m.loss(batch, hist))
        flops[label] = count_flops(steps[label])
        # the profiler sees the same products the counter counts (none missed or doubled)
        seen = product_flops(profiled_products(steps[label]))
        assert flops[label] == pytest.approx(seen, rel=0.02), (label, flops[label], seen)
    times: dict[str, list[float]] = {label: [] for label in steps}
    near: dict[str, list[float]] = {label: [] for label in steps}
    for _ in range(7):  # alternating rounds: the base and today's steps under the same load
        for label, one_step in steps.items():
            times[label].append(_median_seconds(one_step, rounds=1, warmup=0))
            near[label].append(_matmul_gflops(a, b, out, rounds=5))
    rows = []
    for label in steps:
        seconds = statistics.median(times[label])
        rate = flops[label] / seconds / 1e9
        rows.append((label, flops[label] / 1e9, seconds, rate, statistics.median(near[label])))
        name = label.replace("[base]", "_base")
        benchmark.extra_info[f"{name}_gflop_per_step"] = flops[label] / 1e9
        benchmark.extra_info[f"{name}_gflops"] = rate
    seconds_of = {label: sec for label, _, sec, _, _ in rows}
    with capsys.disabled():
        print(f"\n{torch.get_num_threads()} thread(s), {AGENTS} agents; float32 "
              f"{MATMUL_SIZE}x{MATMUL_SIZE} mm: {peak:.1f} GFLOP/s")
        print(f"{'model':12} {'GFLOP/step':>11} {'step (s)':>9} {'GFLOP/s':>8} {'of mm':>6} "
              f"{'mm near':>8} {'of near':>8} {'x base':>7}")
        for label, gflop, seconds, rate, mm_near in rows:
            base = f"{label}[base]"
            gain = f"{seconds_of[base] / seconds:7.2f}" if base in seconds_of else ""
            print(f"{label:12} {gflop:11.3f} {seconds:9.4f} {rate:8.2f} {rate / peak:6.1%} "
                  f"{mm_near:8.1f} {rate / mm_near:8.1%} {gain}")


def _shape_seconds(m: int, k: int, n: int) -> float:
    """Median CPU time of one ``m x k @ k x n`` float32 product, operands hot in cache."""
    gen = torch.Generator().manual_seed(0)
    a, b = torch.randn(m, k, generator=gen), torch.randn(k, n, generator=gen)
    out = torch.empty(m, n)
    reps = max(5, int(2e7 / (2 * m * k * n)))

    def block() -> None:
        for _ in range(reps):
            torch.mm(a, b, out=out)

    return _median_seconds(block, rounds=5, warmup=1) / reps


@pytest.mark.benchmark(timer=time.process_time)
def test_training_step_matmul_ceiling(benchmark, training_batch, capsys, one_thread) -> None:
    """How near each model's training step can get to the matmul rate: the step's own matrix
    products (every ``mm``/``addmm``/``addmm_`` shape and count of one step, forward and backward),
    each timed alone with hot operands, give the time the step cannot go below and the share of the
    512 x 512 rate it would reach if everything else cost nothing; the rest of the step's time is
    the other operations (elementwise, LayerNorm, gathers, the optimiser, autograd)."""
    batch, hist = training_batch
    a, b, out = _matmul_operands()
    benchmark.pedantic(lambda: torch.mm(a, b, out=out), rounds=50, iterations=1, warmup_rounds=2)
    peak = 2 * MATMUL_SIZE**3 / benchmark.stats.stats.median / 1e9
    rows = []
    for name, cls in {"sgnet": SGNetPredictor, **TODAY}.items():
        torch.manual_seed(0)
        model = cls().train()
        one_step = _training_step([model], lambda m=model: m.loss(batch, hist))
        flops = count_flops(one_step)
        shapes = profiled_products(one_step)
        mm_flops = product_flops(shapes)
        mm_s = sum(_shape_seconds(m, k, n) * c for (m, k, n), c in shapes.items())
        step_s = _median_seconds(one_step, rounds=7)
        # the profiler saw the same products the flop counter counted (no op missed or doubled)
        assert mm_flops == pytest.approx(flops, rel=0.02), (name, mm_flops, flops)
        assert 0 < mm_s < step_s
        rows.append((name, flops / 1e9, step_s, mm_s))
        benchmark.extra_info[f"{name}_step_s"] = step_s
        benchmark.extra_info[f"{name}_matmul_alone_s"] = mm_s
    with capsys.disabled():
        print(f"\n1 thread, {AGENTS} agents; float32 {MATMUL_SIZE}x{MATMUL_SIZE} mm: "
              f"{peak:.1f} GFLOP/s")
        print(f"{'model':6} {'GFLOP':>6} {'step ms':>8} {'of mm':>6} {'products alone ms':>18} "
              f"{'ceiling':>8} {'rest ms':>8} {'rest for 50 %':>14}")
        for name, gflop, step_s, mm_s in rows:
            need = gflop / (0.5 * peak) - mm_s  # the rest may cost at most this for 50 %
            print(f"{name:6} {gflop:6.3f} {step_s * 1e3:8.1f} {gflop / step_s / peak:6.1%} "
                  f"{mm_s * 1e3:18.1f} {gflop / mm_s / peak:8.1%} {(step_s - mm_s) * 1e3:8.1f} "
                  f"{need * 1e3:14.1f}")
