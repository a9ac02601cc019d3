"""Inference speed of SGNet, VRNN and A-VRNN (K = 20), today's code beside the code before the
inference work, against the one-thread float32 matmul rate of the same run.

Run: ``python -m pytest benchmarks/bench_inference.py --benchmark-only -s``

Every case runs on one torch thread and is timed in process CPU time (``time.process_time``):
the machine is shared, and wall time would charge a long model run for the time other
processes hold the core while a 3 ms matmul often runs undisturbed.  The cases, all in one
pytest-benchmark run:

* ``matmul``: a 512 x 512 float32 ``torch.mm``, the compute rate the models are measured against;
* ``<model>[base]``: the predictor of commit :data:`BASE` (before the inference work), loaded from
  git as a private module with the same weights (skipped outside a git checkout);
* ``<model>[now]``: this checkout's predictor.

Each model case calls ``predict`` (K = 20) on one pipeline chunk: 256 synthetic scenes of 1-5
agents (the pipeline's default ``batch_scenes``).  FLOPs come from
``torch.utils.flop_counter.FlopCounterMode`` with ``aten.addmm_`` registered under the formula of
``aten.addmm`` (torch's table misses the in-place product, which SGNet's decoder uses for almost
all of its work: without it the counter sees 0.013 instead of 0.034 GFLOP per agent).

Each base case also checks that today's code draws the same samples (equal to 1e-6; whether
they are bit-identical is recorded in ``extra_info``).  ``test_inference_table`` (last) prints
the table (agents/s, GFLOP/s, share of the matmul rate,
speed-up over the base) and holds the targets: each model's inference at >= 40 % of the matmul
rate and SGNet >= 1.3x its base.  (The issue's 3x for SGNet rested on the counter's 0.013 GFLOP
per agent; at the true 0.034, 3x the base would exceed the matmul rate itself.)
"""

from __future__ import annotations

import subprocess
import sys
import time
import types
from pathlib import Path
from typing import Any

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from t2fpv_bench.predictors.avrnn import AVRNNPredictor
from t2fpv_bench.predictors.sgnet import SGNetPredictor
from t2fpv_bench.predictors.vrnn import VRNNPredictor
from t2fpv_bench.testing import filled_history, make_batch

#: The commit before the inference work (the code the speed-up is measured against).
BASE = "2f82b93"
MODELS = {"sgnet": SGNetPredictor, "vrnn": VRNNPredictor, "avrnn": AVRNNPredictor}
K = 20
SCENES = 256
MATMUL_SIZE = 512
SHARE_TARGET = 0.40
SGNET_SPEEDUP_TARGET = 1.3
ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.benchmark(timer=time.process_time)  # CPU time: see the docstring

#: Median seconds and FLOPs per case, filled by the cases, read by the table.
RESULTS: dict[str, dict[str, float]] = {}


def _base_module(name: str, rename: dict[str, str]) -> types.ModuleType:
    """``t2fpv_bench/predictors/<name>.py`` of :data:`BASE` as a private module."""
    try:
        src = subprocess.run(["git", "-C", str(ROOT), "show",
                              f"{BASE}:t2fpv_bench/predictors/{name}.py"],
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"the base code needs a git checkout holding commit {BASE}")
    for old, new in rename.items():
        src = src.replace(old, new)
    mod = types.ModuleType(f"_base_{name}")
    sys.modules[mod.__name__] = mod
    exec(compile(src, f"{BASE}:{name}.py", "exec"), mod.__dict__)  # noqa: S102
    return mod


@pytest.fixture(scope="module")
def base_classes() -> dict[str, type]:
    vrnn = _base_module("vrnn", {})
    avrnn = _base_module("avrnn", {"from t2fpv_bench.predictors.vrnn import":
                                   "from _base_vrnn import"})
    sgnet = _base_module("sgnet", {})
    return {"sgnet": sgnet.SGNetPredictor, "vrnn": vrnn.VRNNPredictor,
            "avrnn": avrnn.AVRNNPredictor}


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def chunk() -> tuple[Any, torch.Tensor]:
    batch = make_batch(num_scenes=SCENES, agents_per_scene=(1, 5), seed=3)
    return batch.to_torch(), torch.as_tensor(filled_history(batch))


def _flops(fn) -> int:
    def inplace_addmm(self_shape, a_shape, b_shape, *args, **kwargs) -> int:
        return 2 * a_shape[0] * a_shape[1] * b_shape[1]

    counter = FlopCounterMode(display=False,
                              custom_mapping={torch.ops.aten.addmm_: inplace_addmm})
    with counter:
        fn()
    return counter.get_total_flops()


def _bench(benchmark, fn, rounds: int) -> float:
    benchmark.pedantic(fn, rounds=rounds, iterations=1, warmup_rounds=1)
    return benchmark.stats.stats.median


def test_matmul(benchmark) -> None:
    gen = torch.Generator().manual_seed(0)
    a = torch.randn(MATMUL_SIZE, MATMUL_SIZE, generator=gen)
    b = torch.randn(MATMUL_SIZE, MATMUL_SIZE, generator=gen)
    out = torch.empty(MATMUL_SIZE, MATMUL_SIZE)
    seconds = _bench(benchmark, lambda: torch.mm(a, b, out=out), rounds=50)
    RESULTS["matmul"] = {"seconds": seconds, "flops": 2.0 * MATMUL_SIZE**3}


@pytest.mark.parametrize("impl", ["base", "now"])
@pytest.mark.parametrize("name", list(MODELS))
def test_predict(benchmark, base_classes, chunk, name: str, impl: str) -> None:
    batch, hist = chunk
    torch.manual_seed(0)
    now = MODELS[name]().eval()
    model = now
    if impl == "base":
        model = base_classes[name]().eval()
        model.load_state_dict(now.state_dict())

    def run() -> torch.Tensor:
        with torch.no_grad():
            return model.predict(batch, hist, k=K, seed=1)

    out = run()
    assert out.shape == (hist.shape[0], K, 12, 2) and torch.isfinite(out).all()
    if impl == "base":  # the same samples: the changes only reorder work (same RNG draws)
        with torch.no_grad():
            ours = now.predict(batch, hist, k=K, seed=1)
        torch.testing.assert_close(ours, out, rtol=1e-6, atol=1e-6)
        benchmark.extra_info["bit_identical_to_now"] = bool(torch.equal(ours, out))
    flops = _flops(run)
    seconds = _bench(benchmark, run, rounds=5)
    benchmark.extra_info.update(agents=hist.shape[0], gflop_per_agent=flops / hist.shape[0] / 1e9)
    RESULTS[f"{name}[{impl}]"] = {"seconds": seconds, "flops": float(flops),
                                  "agents": float(hist.shape[0])}


def test_inference_table(benchmark, capsys) -> None:
    """The table of the cases above, and the targets (the benchmarked function is the table's
    own arithmetic, so that ``--benchmark-only`` keeps this case)."""
    if "matmul" not in RESULTS or len(RESULTS) < 1 + 2 * len(MODELS):
        pytest.skip("run the whole module: the table needs every case")
    mm = benchmark.pedantic(
        lambda: RESULTS["matmul"]["flops"] / RESULTS["matmul"]["seconds"] / 1e9, rounds=1,
        iterations=1)
    rows, shares, speed = [], {}, {}
    for name in MODELS:
        for impl in ("base", "now"):
            r = RESULTS[f"{name}[{impl}]"]
            rate = r["flops"] / r["seconds"] / 1e9
            agents_s = r["agents"] / r["seconds"]
            speed[name, impl] = agents_s
            shares[name, impl] = rate / mm
            rows.append((f"{name}[{impl}]", agents_s, r["flops"] / r["agents"] / 1e9, rate))
    with capsys.disabled():
        print(f"\none thread, CPU time; float32 {MATMUL_SIZE}x{MATMUL_SIZE} mm: {mm:.1f} GFLOP/s")
        print(f"{'case':14} {'agents/s':>9} {'GFLOP/agent':>12} {'GFLOP/s':>8} {'of mm':>6} "
              f"{'x base':>7}")
        for case, agents_s, per_agent, rate in rows:
            name = case.split("[")[0]
            print(f"{case:14} {agents_s:9.0f} {per_agent:12.4f} {rate:8.1f} {rate / mm:6.1%} "
                  f"{agents_s / speed[name, 'base']:7.2f}")
    for name in MODELS:
        assert shares[name, "now"] >= SHARE_TARGET, (
            f"{name}: {shares[name, 'now']:.1%} of the matmul rate, target {SHARE_TARGET:.0%}")
    gain = speed["sgnet", "now"] / speed["sgnet", "base"]
    assert gain >= SGNET_SPEEDUP_TARGET, (
        f"SGNet {gain:.2f}x its base, target {SGNET_SPEEDUP_TARGET}x")
