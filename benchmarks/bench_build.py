"""Benchmark: a full `sim` build of all 5 folds with 2 workers.

Targets (the 2-core reference machine): under 5 minutes and a peak memory of the whole process
tree under 4 GiB.  Peak memory is sampled from /proc (sum of the RSS of this process and all its
descendants, every 0.1 s) and cross-checked with ``getrusage`` (self + largest child).

Run: ``python -m pytest benchmarks/bench_build.py -q -s`` (occupies both cores for minutes).
With ``T2FPV_BENCH_BUILD_OUT=DIR`` (a directory that does not exist yet) the built dataset is
kept there instead of a temporary directory, so the benchmarked build can be used.
"""

from __future__ import annotations

import os
import resource
import threading
import time
from pathlib import Path

import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.dataset.build import build_dataset

TIME_LIMIT_S = 300.0
MEMORY_LIMIT_B = 4 * 1024**3
WORKERS = 2


def _raw_dir() -> Path:
    env = os.environ.get("T2FPV_BENCH_RAW")
    path = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data" / "eth_ucy"
    if not path.is_dir():
        pytest.fail("raw ETH/UCY data not found: set T2FPV_BENCH_RAW")
    return path


def _tree_rss(pid: int) -> int:
    """Sum of VmRSS (bytes) of ``pid`` and its descendants."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/status") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
                        break
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    todo += [int(c) for c in fh.read().split()]
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
    return total


class _PeakSampler:
    def __init__(self, interval: float = 0.1):
        self.peak = 0
        self.interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        me = os.getpid()
        while not self._stop.is_set():
            self.peak = max(self.peak, _tree_rss(me))
            self._stop.wait(self.interval)

    def __enter__(self) -> _PeakSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def test_full_sim_build(benchmark, tmp_path):
    raw = _raw_dir()
    keep = os.environ.get("T2FPV_BENCH_BUILD_OUT")
    out = Path(keep) if keep else tmp_path / "sim"
    with _PeakSampler() as sampler:
        t0 = time.perf_counter()
        benchmark.pedantic(build_dataset, args=(raw, out),
                           kwargs={"source": "sim", "seed": 0, "workers": WORKERS,
                                   "progress": False},
                           rounds=1, iterations=1)
        seconds = time.perf_counter() - t0
    rusage_peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                   + resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) * 1024
    peak = max(sampler.peak, rusage_peak)
    ds = Dataset.open(out)
    benchmark.extra_info.update({"seconds": round(seconds, 1), "peak_tree_rss_bytes": peak,
                                 "sampled_peak_bytes": sampler.peak,
                                 "rusage_peak_bytes": rusage_peak,
                                 "content_hash": ds.content_hash})
    print(f"\nfull sim build, {WORKERS} workers: {seconds:.1f} s, peak tree RSS "
          f"{sampler.peak / 2**30:.2f} GiB (sampled), {rusage_peak / 2**30:.2f} GiB "
          f"(getrusage self + largest child); content hash {ds.content_hash}")
    assert ds.stats["univ"]["test"]["num_ego"] == 24334
    assert seconds < TIME_LIMIT_S, f"build took {seconds:.0f} s (limit {TIME_LIMIT_S:.0f} s)"
    assert peak < MEMORY_LIMIT_B, f"peak memory {peak / 2**30:.2f} GiB (limit 4 GiB)"
