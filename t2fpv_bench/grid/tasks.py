"""Running one grid task in a worker process (a local pool's or a Ray worker's).

:func:`execute` never raises for a failure of the task itself: it returns a
:class:`TaskResult` whose ``error`` is one line, so one failing cell leaves the others running
and no exception has to cross a process boundary.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from t2fpv_bench.errors import BenchError
from t2fpv_bench.grid.plan import Task


@dataclass(frozen=True)
class TaskResult:
    """What a task reports back: its key, the error line (None on success), wall seconds and,
    for a fold task, the fold's test ``min_ade`` / ``min_fde``."""

    key: tuple
    error: str | None
    seconds: float
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the task succeeded."""
        return self.error is None


def execute(task: Task) -> TaskResult:
    """Run ``task`` with the cache root it names; a failure becomes ``TaskResult.error``."""
    from t2fpv_bench.training.loop import TrainingFailed

    os.environ["T2FPV_BENCH_CACHE"] = task.cache
    t0 = time.perf_counter()
    try:
        metrics = _RUNNERS[task.kind](task)
    except KeyboardInterrupt:
        raise
    except (BenchError, TrainingFailed) as exc:
        return TaskResult(task.key, _one_line(str(exc)), time.perf_counter() - t0)
    except Exception as exc:  # a plugin or library bug: still one line, the grid goes on
        return TaskResult(task.key, _one_line(f"{type(exc).__name__}: {exc}"),
                          time.perf_counter() - t0)
    return TaskResult(task.key, None, time.perf_counter() - t0, metrics)


def _one_line(text: str) -> str:
    return " ".join(text.split()) or "failed (no message)"


def _run_imputer(task: Task) -> dict[str, float]:
    """Train the task's imputer on its fold and seed into the cache, exactly as a run's
    imputer stage does (same seeding, same cache key), so the runs find it there."""
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.raw import cache_root
    from t2fpv_bench.runs.plugins import PluginSet, trainable
    from t2fpv_bench.runs.stages import train_imputer
    from t2fpv_bench.training.checkpoint import configure_torch, seed_everything
    from t2fpv_bench.training.profiles import resolve_profile

    config = task.config
    configure_torch(config.threads)
    ds = Dataset.open(Path(config.dataset))
    plugins = PluginSet.from_names({"imputer": config.imputer},
                                   {"imputer": config.options("imputer")})
    seed_everything(config.seed)
    imputer = plugins.make("imputer")
    if config.device != "cpu":
        imputer.to(config.device)
    if not trainable(imputer):  # nothing to train (the plan only makes tasks for trainers)
        return {}
    profile = resolve_profile(config.profile)
    stage = train_imputer(ds, task.fold, profile, config.seed, imputer, cache_root(), False,
                          config.device)
    return {"best_val_history_error": float(stage["best_val_history_error"])}


def _run_fold(task: Task) -> dict[str, float]:
    """One fold of the cell's run (the library skips it when it is already finished)."""
    from t2fpv_bench.runs import run

    record = run(replace(task.config, folds=(task.fold,)))
    test = record["folds"][task.fold]["test"]
    return {"min_ade": float(test["min_ade"]), "min_fde": float(test["min_fde"])}


def _run_finalize(task: Task) -> dict[str, float]:
    """The cell's record over all the grid's folds (all finished: nothing trains)."""
    from t2fpv_bench.runs import run

    record: dict[str, Any] = run(task.config)
    if record["status"] != "complete":
        raise BenchError(f"{task.cell}: record status {record['status']}")
    return {"min_ade": float(record["average"]["min_ade"]),
            "min_fde": float(record["average"]["min_fde"])}


_RUNNERS = {"imputer": _run_imputer, "fold": _run_fold, "finalize": _run_finalize}
