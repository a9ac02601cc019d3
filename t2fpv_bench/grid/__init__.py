"""Experiment grids: every (imputer, predictor, CoFE setting, seed) cell as a benchmark run,
each (cell, fold) an independent task, on a local process pool or a Ray cluster.

* :mod:`~t2fpv_bench.grid.plan`: :class:`GridSpec`, the cells and their tasks;
* :mod:`~t2fpv_bench.grid.tasks`: running one task in a worker;
* :mod:`~t2fpv_bench.grid.executors`: the local pool and Ray;
* :mod:`~t2fpv_bench.grid.schedule`: running the tasks in dependency order;
* :mod:`~t2fpv_bench.grid.progress`: the status line;
* :mod:`~t2fpv_bench.grid.summary`: every cell's fold-average minADE / minFDE.

The shared work is done once: the dataset is opened (or built) before any task, and a trainable
imputer is trained once per fold and seed before the cells that use it.  A grid run again skips
every finished fold, so an interrupted grid resumes; the numbers are those ``t2fpv-bench run``
gives for the same cell, whichever executor computed them.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

from t2fpv_bench.grid.plan import GridError, GridSpec, check_names, plan_grid

__all__ = ["GridError", "GridSpec", "plan_line", "preview_grid", "run_grid_spec"]


def plan_line(plan: Any, content_hash: str, slots: int) -> str:
    """The line printed before a grid starts: its size and the task count the status line
    counts down (imputer stages + fold tasks + one record per cell)."""
    from t2fpv_bench.tables import plural

    spec = plan.spec
    return (f"grid: {plural(len(plan.cells), 'cell')} x {plural(len(spec.folds), 'fold')} on "
            f"dataset {content_hash[:12]}: {plural(plan.num_tasks, 'task')} to run "
            f"({plural(len(plan.imputer_tasks), 'imputer stage')}, "
            f"{plural(len(plan.fold_tasks), 'fold task')}, {plural(len(plan.cells), 'record')}"
            f"), {plural(len(plan.skipped), 'fold')} already finished; "
            f"{plural(slots, 'task')} at a time")


def run_grid_spec(spec: GridSpec, executor: str = "local", jobs: int | None = None,
                  address: str | None = None, gpus_per_task: float | None = None,
                  progress: bool = True, stream: TextIO | None = None) -> dict[str, Any]:
    """Plan and run the grid ``spec``; return its summary (see
    :func:`~t2fpv_bench.grid.summary.summarize`: ``failures`` lists the failed tasks)."""
    from t2fpv_bench.grid.executors import make_executor
    from t2fpv_bench.grid.progress import GridProgress
    from t2fpv_bench.grid.schedule import run_grid
    from t2fpv_bench.grid.summary import summarize

    ds, plan, cache = _planned(spec, jobs, progress)
    stream = stream if stream is not None else sys.stderr
    pool = make_executor(executor, jobs, spec.threads, spec.device, address, gpus_per_task)
    if progress:
        print(plan_line(plan, ds.content_hash, pool.slots), file=stream)
        if plan.fold_tasks:
            _print_estimate(plan, ds, jobs, stream)
    display = GridProgress([c.name for c in plan.cells], plan.num_tasks, stream, progress,
                           records=len(plan.cells))
    outcome = run_grid(plan, pool, display, cache)
    pool.close()
    return summarize(plan, outcome)


def _planned(spec: GridSpec, jobs: int | None, progress: bool) -> tuple[Any, Any, str]:
    """The checks before any work, then (dataset, plan, cache root) of ``spec``."""
    from t2fpv_bench.dataset.cache import open_dataset
    from t2fpv_bench.grid.executors import check_workers
    from t2fpv_bench.raw import cache_root

    check_workers(jobs)  # before the dataset is opened (or built)
    trains = check_names(spec)  # a bad name fails here, before any work
    ds = open_dataset(spec.dataset, spec.raw, workers=jobs or 1, progress=progress)
    cache = str(cache_root().resolve())
    return ds, plan_grid(spec, ds.root.resolve(), trains, cache), cache


def _todo(plan: Any) -> dict[str, list[str]]:
    """Cell name -> the folds its fold tasks will run."""
    return {c.name: [t.fold for t in plan.fold_tasks if t.cell == c.name] for c in plan.cells}


def preview_grid(spec: GridSpec, jobs: int | None = None, estimate: bool = True,
                 progress: bool = True) -> dict[str, Any]:
    """What running ``spec`` would do, without running it: the plan's task counts and per cell
    (names, run directory) the folds already finished and those still to run, with the
    estimated seconds of each cell's remaining folds and their sum (``estimated_s``; None
    without ``estimate``; an imputer stage shared by cells is counted in each, so the sum is an
    upper bound)."""
    ds, plan, _ = _planned(spec, jobs, progress)
    todo = _todo(plan)
    est = None
    if estimate and plan.fold_tasks:
        from t2fpv_bench.runs.estimate import estimate_grid

        est = estimate_grid([(c.config, todo[c.name]) for c in plan.cells], ds)
    finished = set(plan.skipped)
    cells = []
    for i, c in enumerate(plan.cells):
        cells.append({
            "run": c.name, "dir": str(c.run_dir), "imputer": c.imputer,
            "corrector": c.corrector, "predictor": c.predictor, "seed": c.seed,
            "finished": [f for f in spec.folds if (c.name, f) in finished],
            "to_run": todo[c.name],
            "estimated_s": None if not estimate else est["per_run_s"][i] if est else 0.0})
    return {"out": str(spec.out), "profile": spec.profile, "folds": list(spec.folds),
            "dataset": ds.content_hash,
            "tasks": {"imputer": len(plan.imputer_tasks), "fold": len(plan.fold_tasks),
                      "records": len(plan.cells), "folds_finished": len(plan.skipped)},
            "estimated_s": None if not estimate else est["estimated_s"] if est else 0.0,
            "cells": cells}


def _print_estimate(plan: Any, ds: Any, jobs: int | None, stream: TextIO) -> None:
    """The grid's estimated time, as every training command prints one
    (:func:`~t2fpv_bench.runs.estimate.estimate_grid`)."""
    from t2fpv_bench.runs.estimate import estimate_grid
    from t2fpv_bench.tables import format_duration

    todo = _todo(plan)
    est = estimate_grid([(c.config, todo[c.name]) for c in plan.cells], ds)
    per_job = (f", about {format_duration(est['estimated_s'] / jobs)} with {jobs} jobs"
               if jobs and jobs > 1 else "")
    print(f"grid: estimated time about {format_duration(est['estimated_s'])} of work on this "
          f"machine{per_job}", file=stream)
    if plan.spec.profile == "paper" and est["estimated_s"] > 3600:
        print("  the paper profile is the full reference budget; --profile quick gives "
              "comparable numbers in a fraction of the time", file=stream)
