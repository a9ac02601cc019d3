"""The scheduler's order, on a thread pool standing in for the process pool: imputer stages
before the folds that use them, one task per cell at a time, a cell's record after its folds,
failures reported with the others going on."""

from __future__ import annotations

import io
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import pytest

from t2fpv_bench.grid.plan import GridSpec, Task, plan_grid
from t2fpv_bench.grid.progress import GridProgress
from t2fpv_bench.grid.schedule import run_grid
from t2fpv_bench.grid.tasks import TaskResult

TINY = "tests.support:TinyPredictor"


class FakeExecutor:
    """Runs no work: every task sleeps a little and logs its start and end."""

    def __init__(self, slots: int, fail=lambda task: None) -> None:
        self.slots = slots
        self.fail = fail
        self.pool = ThreadPoolExecutor(slots + 2)  # more threads than slots: a scheduler bug
        self.lock = threading.Lock()               # that overfills shows as > slots in flight
        self.log: list[tuple[str, tuple]] = []
        self.flight = 0
        self.most = 0

    def submit(self, task: Task) -> Future:
        def work() -> TaskResult:
            with self.lock:
                self.log.append(("start", task.key))
                self.flight += 1
                self.most = max(self.most, self.flight)
            time.sleep(0.01 if task.kind != "imputer" else 0.05)
            with self.lock:
                self.log.append(("end", task.key))
                self.flight -= 1
            return TaskResult(task.key, self.fail(task), 0.01)
        return self.pool.submit(work)

    def close(self, cancel: bool = False) -> None:
        self.pool.shutdown()


def _plan(tmp_path, **kw):
    spec = GridSpec(**{"imputers": ["linear", "naomi"], "predictors": [TINY], "cofe": "both",
                       "profile": "smoke", "seeds": [1], "folds": ["eth", "hotel", "univ"],
                       "out": tmp_path / "g", **kw})
    return plan_grid(spec, tmp_path / "ds", {"linear": False, "naomi": True}, "cache")


def _run(plan, executor):
    progress = GridProgress([c.name for c in plan.cells], 1, io.StringIO(), enabled=False)
    return run_grid(plan, executor, progress, "cache")


def _index(log, event, key):
    return log.index((event, key))


def test_dependency_order_and_one_task_per_cell(tmp_path):
    plan = _plan(tmp_path)
    ex = FakeExecutor(slots=4)
    out = _run(plan, ex)
    log = ex.log
    assert not out.failures and out.done_cells == {c.name for c in plan.cells}
    assert ex.most <= 4
    for task in plan.fold_tasks:
        need = plan.needs.get(task.key)
        if need is not None:  # the naomi folds start after their stage ended
            assert _index(log, "start", task.key) > _index(log, "end", need)
    for cell in plan.cells:
        events = [(e, k) for e, k in log if k[1] == cell.name]
        assert [e for e, _ in events] == ["start", "end"] * 4  # never two at once
        assert events[-1][1][0] == "finalize"  # the record after all three folds
    # while naomi trains, linear cells are already running
    first_stage_end = min(_index(log, "end", t.key) for t in plan.imputer_tasks)
    assert any(e == "start" and k[0] == "fold" for e, k in log[:first_stage_end])


def test_failed_fold_and_failed_stage_leave_the_rest_running(tmp_path):
    plan = _plan(tmp_path)

    def fail(task):
        if task.kind == "imputer" and task.fold == "hotel":
            return "naomi exploded"
        if task.kind == "fold" and task.cell.startswith("linear-cofe") and task.fold == "eth":
            return "cofe exploded"
        return None

    out = _run(plan, FakeExecutor(slots=2, fail=fail))
    labels = dict(out.failures)
    assert labels["imputer naomi seed 1 fold hotel"] == "naomi exploded"
    assert labels["linear-cofe-tiny-smoke-seed1 fold eth"] == "cofe exploded"
    for name in ("naomi-none-tiny-smoke-seed1", "naomi-cofe-tiny-smoke-seed1"):
        assert labels[f"{name} fold hotel"].startswith("not run: imputer naomi seed 1 fold hotel")
        assert ("fold", name, "univ") in out.results  # its other folds still ran
    assert out.failed_cells == {"linear-cofe-tiny-smoke-seed1", "naomi-none-tiny-smoke-seed1",
                                "naomi-cofe-tiny-smoke-seed1"}
    assert out.done_cells == {"linear-none-tiny-smoke-seed1"}
    assert ("fold", "linear-cofe-tiny-smoke-seed1", "univ") in out.results
    assert not any(k[0] == "finalize" and k[1] in out.failed_cells for k in out.results)


def test_executor_error_is_a_task_failure(tmp_path):
    plan = _plan(tmp_path, imputers=["linear"], cofe="off", folds=["eth"])

    class Broken(FakeExecutor):
        def submit(self, task):
            f: Future = Future()
            f.set_exception(RuntimeError("worker died\nbadly"))
            return f

    out = _run(plan, Broken(slots=1))
    assert out.failures == [("linear-none-tiny-smoke-seed1 fold eth",
                             "RuntimeError: worker died badly")]


def test_interrupt_cancels_the_executor(tmp_path):
    plan = _plan(tmp_path, imputers=["linear"], cofe="off", folds=["eth"])

    class Interrupted(FakeExecutor):
        cancelled = None

        def submit(self, task):
            raise KeyboardInterrupt

        def close(self, cancel=False):
            type(self).cancelled = cancel
            super().close()

    with pytest.raises(KeyboardInterrupt):
        _run(plan, Interrupted(slots=1))
    assert Interrupted.cancelled is True


class Gate(io.StringIO):
    """A stream that opens ``event`` once a heartbeat line was written."""

    def __init__(self, event: threading.Event) -> None:
        super().__init__()
        self.event = event

    def write(self, text: str) -> int:
        if "| running" in text:
            self.event.set()
        return super().write(text)


def test_progress_counts_agree_with_the_plan_and_a_long_task_gets_heartbeats(tmp_path):
    from t2fpv_bench.grid import plan_line

    plan = _plan(tmp_path, imputers=["linear"], cofe="both", folds=["eth"])
    assert plan.num_tasks == 4  # 2 fold tasks + 2 records
    line = plan_line(plan, "0123456789abcdef", 2)
    assert "4 tasks to run (0 imputer stages, 2 fold tasks, 2 records)" in line
    assert "0 folds already finished" in line and "2 tasks at a time" in line
    beat = threading.Event()
    stream = Gate(beat)

    class Slow(FakeExecutor):
        def submit(self, task):
            if task.kind == "fold" and "cofe" in task.cell:  # ends after a heartbeat line
                return self.pool.submit(lambda: (beat.wait(30), TaskResult(task.key, None,
                                                                           1.0))[1])
            return super().submit(task)

    progress = GridProgress([c.name for c in plan.cells], plan.num_tasks, stream,
                            records=len(plan.cells), heartbeat=0.02)
    out = run_grid(plan, Slow(slots=2), progress, "cache")
    assert beat.is_set() and not out.failures
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("grid: cells")]
    assert all("/4 |" in ln for ln in lines)  # the plan's count throughout
    for ln in lines:  # a cell counts as done on the line of its record
        if "finished" in ln and "(record)" in ln:
            done = int(ln.split("cells ")[1].split(" done")[0])
            assert done >= 1
    assert lines[-1].split(" | ")[1] == "tasks 4/4" and "done in" in lines[-1]
    assert "ETA" not in lines[-1]


def test_dropped_tasks_leave_the_total(tmp_path):
    plan = _plan(tmp_path, cofe="off", folds=["eth"])  # linear and naomi, one fold

    def fail(task):
        return "naomi exploded" if task.kind == "imputer" else None

    stream = io.StringIO()
    progress = GridProgress([c.name for c in plan.cells], plan.num_tasks, stream,
                            records=len(plan.cells))
    assert plan.num_tasks == 1 + 2 + 2
    out = run_grid(plan, FakeExecutor(slots=2, fail=fail), progress, "cache")
    assert out.done_cells == {"linear-none-tiny-smoke-seed1"}
    last = [ln for ln in stream.getvalue().splitlines() if ln.startswith("grid: cells")][-1]
    assert "tasks 3/3" in last and "done in" in last  # naomi's fold and record will not run
