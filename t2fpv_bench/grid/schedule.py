"""Running a planned grid on an executor, in dependency order.

* an imputer task runs before the fold tasks that use its model, so no two processes train the
  same imputer (the cache is locked as well);
* the tasks of one cell run one at a time (a run directory has one writer at a time);
* once every fold of a cell has finished, its ``finalize`` task writes the cell's record;
* a failed task is reported with its cell and fold and the others go on; the fold tasks that
  needed a failed imputer task are reported as not run.
"""

from __future__ import annotations

from collections import Counter
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from typing import Any

from t2fpv_bench.grid.plan import Plan, Task
from t2fpv_bench.grid.progress import GridProgress
from t2fpv_bench.grid.tasks import TaskResult

#: Tasks of one cell in flight at once (a run directory is locked by the run working in it).
PER_CELL = 1


@dataclass
class GridOutcome:
    """What happened: every task's result by key, and the failures as (label, error)."""

    results: dict[tuple, TaskResult] = field(default_factory=dict)
    failures: list[tuple[str, str]] = field(default_factory=list)
    failed_cells: set[str] = field(default_factory=set)
    done_cells: set[str] = field(default_factory=set)


def run_grid(plan: Plan, executor: Any, progress: GridProgress, cache: str) -> GridOutcome:
    """Run the plan's tasks on ``executor`` (see :mod:`t2fpv_bench.grid.executors`); Ctrl-C
    kills the tasks in flight and re-raises."""
    try:
        return _loop(plan, executor, progress, cache)
    except KeyboardInterrupt:
        executor.close(cancel=True)
        raise
    finally:
        progress.close()


def _loop(plan: Plan, executor: Any, progress: GridProgress, cache: str) -> GridOutcome:
    out = GridOutcome()
    cells = {c.name: c for c in plan.cells}
    pending_folds = Counter(t.cell for t in plan.fold_tasks)
    stage_ok: dict[tuple, bool | None] = {t.key: None for t in plan.imputer_tasks}
    queue: list[Task] = [*plan.imputer_tasks, *plan.fold_tasks]
    queue[:0] = [plan.finalize_task(c, cache) for c in plan.cells if not pending_folds[c.name]]
    running: dict[Future, Task] = {}
    in_cell: Counter = Counter()

    def fail(task: Task, error: str) -> None:
        out.failures.append((task.label(), error))
        if task.cell is not None:
            out.failed_cells.add(task.cell)
            progress.cell_failed(task.cell)

    def drop_record(cell: str | None) -> None:
        """A cell with no fold left to run but a failure gets no record task."""
        if cell is not None and not pending_folds[cell] and cell in out.failed_cells:
            progress.dropped(record=True)

    while queue or running:
        for task in [t for t in queue if stage_ok.get(plan.needs.get(t.key)) is False]:
            queue.remove(task)  # its imputer failed: it cannot run
            need = plan.needs[task.key]
            fail(task, f"not run: {need[1]} fold {need[2]} failed")
            progress.note(f"grid: FAILED {task.label()}: {out.failures[-1][1]}")
            progress.dropped()
            pending_folds[task.cell] -= 1
            drop_record(task.cell)
        for task in list(queue):
            if len(running) >= executor.slots:
                break
            if task.cell is not None and in_cell[task.cell] >= PER_CELL:
                continue
            if stage_ok.get(plan.needs.get(task.key), True) is not True:
                continue  # its imputer is still training
            queue.remove(task)
            running[executor.submit(task)] = task
            if task.cell is not None:
                in_cell[task.cell] += 1
            progress.started(task.cell, task.label())
        if not running:
            break
        done, _ = wait(list(running), timeout=progress.wait_s, return_when=FIRST_COMPLETED)
        if not done:
            progress.tick()
            continue
        for future in done:
            task = running.pop(future)
            result = _result(future, task)
            out.results[task.key] = result
            if task.cell is not None:
                in_cell[task.cell] -= 1
            if task.kind == "finalize" and result.ok:
                out.done_cells.add(str(task.cell))
                progress.cell_done(str(task.cell))  # before its line, which counts it
            progress.finished_task(task.cell, task.label(), result.error, result.seconds,
                                   record=task.kind == "finalize")
            if not result.ok:
                fail(task, str(result.error))
            if task.kind == "imputer":
                stage_ok[task.key] = result.ok
            elif task.kind == "fold":
                pending_folds[task.cell] -= 1
                if not pending_folds[task.cell] and task.cell not in out.failed_cells:
                    queue.insert(0, plan.finalize_task(cells[task.cell], cache))
                drop_record(task.cell)
    progress.finish()
    return out


def _result(future: Future, task: Task) -> TaskResult:
    """The task's result, or a failure for an executor error (a worker died, Ray failed)."""
    try:
        return future.result()
    except Exception as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__
        return TaskResult(task.key, f"{type(exc).__name__}: {message}"[:2000], 0.0)
