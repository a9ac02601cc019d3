"""A process pool for the builder's work: results in item order, a progress bar, and a Ctrl-C
that ends every worker at once."""

from __future__ import annotations

import multiprocessing
import signal
import sys
from typing import Any

from t2fpv_bench.progress import show_progress


def run_pool(func: Any, items: list[Any], workers: int, progress: bool, desc: str,
             unit: str) -> list[Any]:
    """Return ``[func(item) for item in items]``, run in a pool of ``workers`` processes
    (in this process with 1); ``func`` must be a module-level function."""
    from tqdm import tqdm

    results: list[Any] = [None] * len(items)
    bar = tqdm(total=len(items), desc=desc, unit=unit, file=sys.stderr,
               disable=not show_progress(progress), dynamic_ncols=True)
    try:
        if workers <= 1:
            for i, item in enumerate(items):
                results[i] = func(item)
                bar.update(1)
        else:
            # workers ignore SIGINT: a Ctrl-C (sent to the whole process group) is the parent's
            # to handle, and it ends the pool at once
            pool = multiprocessing.get_context().Pool(workers, initializer=_ignore_sigint)
            try:
                jobs = [(i, func, item) for i, item in enumerate(items)]
                for i, result in pool.imap_unordered(_run_indexed, jobs):
                    results[i] = result
                    bar.update(1)
            except BaseException:
                # failure or Ctrl-C: stop the running units too, not only the queued ones
                pool.terminate()
                pool.join()
                raise
            pool.close()
            pool.join()
    finally:
        bar.close()
    return results


def _run_indexed(job: tuple[int, Any, Any]) -> tuple[int, Any]:
    return job[0], job[1](job[2])


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
