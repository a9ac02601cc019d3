"""The local pool: ``--workers`` tasks in flight at once, in processes that use ``--threads``
threads (torch's and the BLAS libraries' pools)."""

from __future__ import annotations

import os

import pytest

from t2fpv_bench.grid.executors import THREAD_VARIABLES, ExecutorError, LocalExecutor


def _meet(folder: str) -> tuple[int, dict[str, str], int | None]:
    """In a worker: check in, wait until the other task has checked in too (both in flight
    at once), report the threads (torch's when this process has imported it)."""
    import sys
    import time

    open(os.path.join(folder, str(os.getpid())), "w").close()
    for _ in range(12000):  # a minute at most; the test fails if the other never comes
        if len(os.listdir(folder)) >= 2:
            break
        time.sleep(0.005)
    torch = sys.modules.get("torch")
    return (os.getpid(), {v: os.environ.get(v, "") for v in THREAD_VARIABLES},
            None if torch is None else torch.get_num_threads())


def test_two_workers_run_two_tasks_at_once_with_one_thread_each(monkeypatch, tmp_path):
    for name in THREAD_VARIABLES:
        monkeypatch.setenv(name, "7")  # the pool overrides whatever the caller had
    pool = LocalExecutor(2, threads=1)
    try:
        futures = [pool._pool.submit(_meet, str(tmp_path)) for _ in range(2)]
        results = [f.result(timeout=180) for f in futures]
    finally:
        pool.close()
    assert results[0][0] != results[1][0]  # two processes, each saw the other check in
    assert len(os.listdir(tmp_path)) == 2
    for _, env, torch_threads in results:
        assert env == dict.fromkeys(THREAD_VARIABLES, "1") and torch_threads in (None, 1)


def test_bad_sizes_are_refused():
    with pytest.raises(ExecutorError, match="--workers 0: expected at least 1"):
        LocalExecutor(0)
    with pytest.raises(ExecutorError, match="--threads 0"):
        LocalExecutor(1, threads=0)


def test_make_executor_sizes_the_local_pool():
    from t2fpv_bench.grid.executors import make_executor

    pool = make_executor("local", 2, 1, "cpu")  # no worker starts before the first task
    try:
        assert (pool.slots, pool.threads) == (2, 1)
    finally:
        pool.close()


def test_bad_worker_count_fails_before_the_dataset_is_opened(tmp_path, monkeypatch):
    import t2fpv_bench.dataset.cache as cache
    from t2fpv_bench.grid import GridSpec, run_grid_spec

    def never(*a, **k):
        raise AssertionError("the dataset was opened")

    monkeypatch.setattr(cache, "open_dataset", never)
    spec = GridSpec(imputers=["linear"], predictors=["sgnet"], out=tmp_path / "g")
    with pytest.raises(ExecutorError, match="--workers 0: expected at least 1"):
        run_grid_spec(spec, jobs=0, progress=False)
    assert not (tmp_path / "g").exists()
