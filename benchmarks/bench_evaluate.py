"""Speed and memory of `evaluate`: read a predictions file, match ids, compute the metrics.

Target: 150,000 agents x K = 20 (float32) in under 2 s, peak memory under 0.5 GiB (measured:
424 MiB peak RSS for the 288 MB file, of which 337 MiB traced allocations).
Run: ``python -m pytest benchmarks/bench_evaluate.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.dataset import SplitData
from t2fpv_bench.dataset.npzio import write_npz
from t2fpv_bench.evaluation import score_file
from t2fpv_bench.predictions import write_predictions

NUM_AGENTS = 150_000
K = 20
TIME_LIMIT_S = 2.0
MEMORY_LIMIT_BYTES = 512 * 1024**2  # docs/evaluation.md promises < 0.5 GiB


def make_split(num_agents: int, seed: int = 0) -> SplitData:
    """A synthetic split with scenes of 1-6 agents over three raw files."""
    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 7, num_agents)
    start = np.concatenate([[0], np.cumsum(sizes)])
    start = start[start < num_agents]
    start = np.append(start, num_agents).astype(np.int64)
    sizes = np.diff(start)
    scene = np.repeat(np.arange(len(sizes)), sizes)
    is_ego = np.zeros(num_agents, bool)
    is_ego[start[:-1]] = True
    valid = rng.random((num_agents, 8)) < 0.7
    valid[is_ego] = True
    xy = np.cumsum(rng.normal(size=(num_agents, 20, 2)), axis=1).astype(np.float32)
    arrays = {
        "scene_start": start,
        "obs": np.where(valid[..., None], xy[:, :8], np.nan).astype(np.float32),
        "valid": valid,
        "heading": np.zeros((num_agents, 8), np.float32),
        "gt_hist": xy[:, :8],
        "gt_fut": xy[:, 8:],
        "is_ego": is_ego,
        "raw_files": np.array(["univ/test/students001.txt", "univ/test/students003.txt",
                               "eth/test/biwi_eth.txt"]),
        "file_index": (scene % 3).astype(np.int32),
        "window_start": (scene // 3 * 10).astype(np.int64),
        "ego_id": (scene % 1000).astype(np.int64),
        "agent_id": np.arange(num_agents, dtype=np.int64) - start[scene] + scene % 1000,
    }
    return SplitData("univ", "test", arrays)


def write_shuffled(split: SplitData, path: Path, seed: int = 1) -> Path:
    """Write K sampled futures for every agent of ``split``, rows shuffled."""
    rng = np.random.default_rng(seed)
    n = split.num_agents
    perm = rng.permutation(n)
    pred = np.empty((n, K, 12, 2), np.float32)
    for lo in range(0, n, 10_000):
        rows = perm[lo:lo + 10_000]
        noise = rng.standard_normal((len(rows), K, 12, 2), dtype=np.float32)
        pred[lo:lo + 10_000] = split.arrays["gt_fut"][rows][:, None] + noise
    keys = {k: np.asarray(v)[perm] for k, v in split.agent_keys().items()}
    return write_predictions(path, keys, pred)


def evaluate_file(path: Path, split: SplitData) -> dict:
    """What `t2fpv-bench evaluate` does per fold once the dataset is open."""
    return score_file(path, split)


@pytest.fixture(scope="module")
def case(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SplitData, Path]:
    split = make_split(NUM_AGENTS)
    root = tmp_path_factory.mktemp("bench")
    path = write_shuffled(split, root / "pred.npz")
    write_npz(root / "split.npz", split.arrays)
    return path, split, root / "split.npz"


def test_evaluate_speed(benchmark, case) -> None:
    path, split, _ = case
    result = benchmark.pedantic(evaluate_file, args=(path, split), rounds=5, iterations=1,
                                warmup_rounds=1)
    assert result["num_agents"] == NUM_AGENTS
    # noise N(0, 1) per coordinate: minADE over 20 samples is well below the mean error 1.25
    assert 0.5 < result["min_ade"] < 1.25
    median = benchmark.stats.stats.median
    assert median < TIME_LIMIT_S, f"evaluate took {median:.2f} s (limit {TIME_LIMIT_S} s)"


MEMORY_SCRIPT = textwrap.dedent(
    """
    import json, resource, sys, tracemalloc
    from pathlib import Path
    sys.path.insert(0, sys.argv[1])
    import bench_evaluate as b
    from t2fpv_bench.dataset import SplitData
    from t2fpv_bench.dataset.npzio import read_npz

    def hwm():
        # VmHWM: this process's own peak RSS (ru_maxrss would include the parent's peak,
        # which Linux carries over fork + exec)
        try:
            for line in open("/proc/self/status"):
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
        except OSError:
            pass
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    split = SplitData("univ", "test", read_npz(Path(sys.argv[3])))
    before = hwm()
    tracemalloc.start()
    result = b.evaluate_file(Path(sys.argv[2]), split)
    traced = tracemalloc.get_traced_memory()[1]
    print(json.dumps({"peak": hwm(), "before": before, "traced": traced,
                      "num_agents": result["num_agents"]}))
    """
)


def test_evaluate_peak_memory(case) -> None:
    """Peak resident memory of a fresh process that loads the split and evaluates the file."""
    path, _, split_path = case
    proc = subprocess.run(
        [sys.executable, "-c", MEMORY_SCRIPT, str(Path(__file__).parent), str(path),
         str(split_path)],
        capture_output=True, text=True, check=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["num_agents"] == NUM_AGENTS
    print(f"peak RSS {out['peak'] / 2**20:.0f} MiB (before evaluate {out['before'] / 2**20:.0f} "
          f"MiB; peak traced allocations during evaluate {out['traced'] / 2**20:.0f} MiB)")
    assert out["peak"] < MEMORY_LIMIT_BYTES, f"peak RSS {out['peak']} bytes"
    assert out["traced"] < MEMORY_LIMIT_BYTES
