"""Speed and memory of NAOMI imputation, the way the harness runs it (``impute_history``).

Run: ``python -m pytest benchmarks/bench_naomi.py --benchmark-only``

Workload: 100,000 histories (20,000 scenes of an ego and 4 detections, the univ fold's density),
single-resolution NAOMI (the reference configuration, untrained weights: the cost does not
depend on them), one torch thread.  Detection rows miss 44% of their points (the paper's FPV
error rates are 0.28-0.51, Table IV) and keep at least 3 (the dataset's minimum); ego rows are
complete.

Targets (2-core CPU shared with other work, 1 thread): median < 20 s; peak resident memory of
the process < 2 GiB.
"""

from __future__ import annotations

import resource

import numpy as np
import pytest
import torch

from t2fpv_bench.imputers.naomi import NAOMIImputer
from t2fpv_bench.pipeline import impute_history
from t2fpv_bench.testing import make_batch

SCENES = 20_000
AGENTS_PER_SCENE = 5
MISSING_RATE = 0.7  # drawn per point; with 3 points kept per row: 44% of detection points
TARGET_S = 20.0
PEAK_RSS_BYTES = 2 * 1024**3


@pytest.fixture(scope="module")
def histories():
    batch = make_batch(num_scenes=SCENES, agents_per_scene=AGENTS_PER_SCENE,
                       missing_rate=MISSING_RATE, seed=3)
    assert batch.num_agents == 100_000
    return batch


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def test_naomi_impute_100k(benchmark, histories) -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        model = NAOMIImputer().eval()
        out = benchmark.pedantic(lambda: impute_history(histories, model), rounds=3,
                                 iterations=1, warmup_rounds=0)
    finally:
        torch.set_num_threads(threads)
    assert out.shape == (histories.num_agents, 8, 2) and np.isfinite(out).all()
    det = ~histories.is_ego
    median = benchmark.stats.stats.median
    benchmark.extra_info["histories"] = histories.num_agents
    benchmark.extra_info["missing_fraction_detections"] = float(
        1 - histories.valid[det].mean())
    benchmark.extra_info["peak_rss_mib"] = _peak_rss_bytes() / 2**20
    assert median < TARGET_S, f"median {median:.2f} s, target < {TARGET_S} s"
    assert _peak_rss_bytes() < PEAK_RSS_BYTES
