"""Where grid tasks run: a local process pool, or a Ray cluster.

Both hand back :class:`concurrent.futures.Future` objects resolving to a
:class:`~t2fpv_bench.grid.tasks.TaskResult`, so the scheduler does not care which runs them.
``slots`` is how many tasks the scheduler keeps in flight.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from t2fpv_bench.errors import BenchError
from t2fpv_bench.grid.plan import Task
from t2fpv_bench.grid.tasks import execute

#: ``--executor`` choices.
EXECUTORS = ("local", "ray")


class ExecutorError(BenchError):
    """An executor cannot start (Ray missing, cluster unreachable, bad --workers)."""


#: Environment variables that size the thread pools of OpenMP, MKL and OpenBLAS (numpy, torch).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def check_workers(jobs: int | None) -> None:
    """Refuse a task count below 1 (None: the executor's default)."""
    if jobs is not None and jobs < 1:
        raise ExecutorError(f"--workers {jobs}: expected at least 1")


def _init_worker(threads: int) -> None:
    """Pool workers leave Ctrl-C to the parent, which stops them (so none starts a new task),
    and use ``threads`` torch threads (a task's run sets them again)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)


class LocalExecutor:
    """A pool of ``jobs`` worker processes (spawned: no fork of a process holding torch
    threads) on this machine, each with ``threads`` threads: the pool's processes inherit
    ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS`` = ``threads`` (set
    in this process's environment, before any worker starts), so ``jobs`` workers use
    ``jobs * threads`` cores."""

    def __init__(self, jobs: int, threads: int = 1) -> None:
        check_workers(jobs)
        if threads < 1:
            raise ExecutorError(f"--threads {threads}: expected at least 1")
        self.slots = jobs
        self.threads = int(threads)
        for name in THREAD_VARIABLES:
            os.environ[name] = str(self.threads)
        self._pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self.slots, initializer=_init_worker,
                                   initargs=(self.threads,),
                                   mp_context=multiprocessing.get_context("spawn"))

    def submit(self, task: Task) -> Future:
        """Start ``task`` in a worker (a broken pool, e.g. a worker killed, is replaced)."""
        from concurrent.futures.process import BrokenProcessPool

        try:
            return self._pool.submit(execute, task)
        except BrokenProcessPool:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return self._pool.submit(execute, task)

    def close(self, cancel: bool = False) -> None:
        """Stop the pool; with ``cancel`` the running tasks are killed at once."""
        if not cancel:
            self._pool.shutdown(wait=True)
            return
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in processes:
            proc.terminate()
        for proc in processes:
            proc.join(timeout=5)


class RayExecutor:
    """Tasks on a Ray cluster (``address``; None = a new local Ray instance of ``jobs`` CPUs,
    or all of this machine's).  Each task asks for ``threads`` CPUs and, with ``gpus``, that
    many GPUs.  The cluster's workers must import this package and see the same files (the
    dataset, the cache root and the output directory)."""

    def __init__(self, address: str | None, jobs: int | None, threads: int,
                 gpus: float = 0.0) -> None:
        try:
            import ray
        except ImportError:
            raise ExecutorError("--executor ray needs Ray: pip install 't2fpv-bench[ray]' "
                                "(or pip install ray)") from None
        self._ray = ray
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True}
        if address is None and jobs is not None:
            options["num_cpus"] = jobs
        try:
            ray.init(address=address, **options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ExecutorError(f"cannot start Ray (address {address or 'local'}): "
                                f"{' '.join(str(exc).split())}") from None
        total = int(ray.cluster_resources().get("CPU", 1))
        self.slots = jobs if jobs is not None else max(1, total // max(1, threads))
        self._remote = ray.remote(execute).options(num_cpus=threads, num_gpus=gpus,
                                                   max_retries=0)
        self._refs: dict[Future, Any] = {}

    def submit(self, task: Task) -> Future:
        """Send ``task`` to the cluster."""
        ref = self._remote.remote(task)
        future = ref.future()
        self._refs[future] = ref
        future.add_done_callback(lambda f: self._refs.pop(f, None))
        return future

    def close(self, cancel: bool = False) -> None:
        """Disconnect (stopping the local instance); with ``cancel`` the tasks in flight are
        killed first."""
        if cancel:
            for ref in list(self._refs.values()):
                try:
                    self._ray.cancel(ref, force=True)
                except Exception:  # already finished or gone: nothing to stop
                    pass
        self._ray.shutdown()


def make_executor(name: str, jobs: int | None, threads: int, device: str,
                  address: str | None = None, gpus_per_task: float | None = None) -> Any:
    """The executor ``name`` (``local`` or ``ray``).  ``jobs`` None: the machine's CPUs divided
    by ``threads`` (local) or the cluster's (Ray)."""
    if name == "local":
        if address is not None:
            raise ExecutorError("--address needs --executor ray")
        if jobs is None:
            jobs = max(1, (os.cpu_count() or 1) // max(1, threads))
        return LocalExecutor(jobs, threads)
    if name == "ray":
        gpus = gpus_per_task if gpus_per_task is not None else (1.0 if device == "cuda" else 0.0)
        return RayExecutor(address, jobs, threads, gpus)
    raise ExecutorError(f"unknown executor {name!r}: expected one of {', '.join(EXECUTORS)}")
