"""The grid's progress display: cells done / running / left, tasks, elapsed time and an ETA.

On a terminal one status line is rewritten in place (also while tasks run, at every
:meth:`GridProgress.tick`); otherwise (a log file, CI) a line is printed whenever a task starts
or finishes, and every ``heartbeat`` seconds in between.  A failed task always gets a line of
its own.

The counts agree with the plan line: ``tasks n/N`` counts every task the grid runs (imputer
stages, fold tasks and cell records), and a task that will not run (its imputer stage failed,
or the record of a cell with a failed fold) leaves ``N``.  The ETA weighs the imputer and fold
tasks only (a record takes a moment), and once every task has finished the line says ``done``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from typing import TextIO

from t2fpv_bench.tables import format_duration

#: Seconds between status lines off a terminal while tasks run (and between rewrites on one).
HEARTBEAT_S = 60.0


class GridProgress:
    """Counts of a grid's cells and tasks.  ``cells``: every cell's name; ``tasks``: how many
    tasks will run (the skipped ones not included), ``records`` of them cell records."""

    def __init__(self, cells: Iterable[str], tasks: int, stream: TextIO | None = None,
                 enabled: bool = True, clock: Callable[[], float] = time.monotonic,
                 records: int = 0, heartbeat: float = HEARTBEAT_S) -> None:
        self.cells = list(cells)
        self.total = tasks
        self.records = records
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.clock = clock
        self.heartbeat = float(heartbeat)
        self.start_time = clock()
        self.finished = 0
        self.finished_records = 0
        self.failed = 0
        self._running: dict[str, int] = {}
        self._done: set[str] = set()
        self._failed_cells: set[str] = set()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._dirty = False
        self._last_line = self.start_time

    # ------------------------------------------------------------------ events
    def started(self, cell: str | None, label: str = "") -> None:
        """A task of ``cell`` (None: an imputer stage) started."""
        if cell is not None:
            self._running[cell] = self._running.get(cell, 0) + 1
        self._show(f"started {label}" if label else "")

    def finished_task(self, cell: str | None, label: str, error: str | None,
                      seconds: float, record: bool = False) -> None:
        """A task ended (``error`` None: it succeeded; ``record``: a cell's record)."""
        self.finished += 1
        self.finished_records += bool(record)
        if cell is not None:
            self._running[cell] -= 1
            if not self._running[cell]:
                del self._running[cell]
        if error is not None:
            self.failed += 1
            if cell is not None:
                self._failed_cells.add(cell)
            self.note(f"grid: FAILED {label}: {error}")
        self._show(f"finished {label} ({format_duration(seconds)})")

    def dropped(self, record: bool = False) -> None:
        """A planned task will not run (``record``: a cell's record)."""
        self.total -= 1
        self.records -= bool(record)

    def cell_done(self, cell: str) -> None:
        """Every task of ``cell`` succeeded and its record is written (call it before the
        record task's :meth:`finished_task`, so that its line counts the cell)."""
        self._done.add(cell)

    def cell_failed(self, cell: str) -> None:
        """A task of ``cell`` failed or could not run."""
        self._failed_cells.add(cell)

    @property
    def wait_s(self) -> float:
        """How long the scheduler waits for a task before calling :meth:`tick`: a couple of
        seconds on a terminal (its elapsed time moves), else ``heartbeat``."""
        return min(2.0, self.heartbeat) if self._tty and self.enabled else self.heartbeat

    def tick(self) -> None:
        """Time passed with no event: refresh the terminal line, or print a status line off a
        terminal when ``heartbeat`` seconds passed since the last one."""
        if self._tty or self.clock() - self._last_line >= self.heartbeat:
            self._show("running")

    def finish(self) -> None:
        """Every task has run or been dropped: the final status line."""
        self._show("end")

    # ------------------------------------------------------------------ state
    def counts(self) -> dict[str, int]:
        """Cells ``done``, ``running``, ``failed``, ``left``; tasks ``finished`` of ``total``."""
        running = len([c for c in self._running if c not in self._failed_cells])
        failed = len(self._failed_cells)
        done = len(self._done - self._failed_cells)
        return {"done": done, "running": running, "failed": failed,
                "left": len(self.cells) - done - running - failed,
                "finished": self.finished, "total": self.total}

    def eta(self) -> float | None:
        """Seconds left at the rate the imputer and fold tasks have finished so far (None
        before the first; 0 when none is left)."""
        work_total = self.total - self.records
        work_done = self.finished - self.finished_records
        if work_done >= work_total:
            return 0.0
        if not work_done:
            return None
        elapsed = self.clock() - self.start_time
        return elapsed / work_done * (work_total - work_done)

    def status(self) -> str:
        """The status line."""
        c = self.counts()
        failed = f", {c['failed']} failed" if c["failed"] else ""
        elapsed = format_duration(self.clock() - self.start_time)
        if c["finished"] >= c["total"]:
            tail = f"done in {elapsed}"
        else:
            eta = self.eta()
            tail = f"{elapsed} elapsed, ETA {'--' if eta is None else format_duration(eta)}"
        return (f"grid: cells {c['done']} done, {c['running']} running, {c['left']} left"
                f"{failed} | tasks {c['finished']}/{c['total']} | {tail}")

    # ------------------------------------------------------------------ output
    def _show(self, last: str = "") -> None:
        if not self.enabled:
            return
        self._last_line = self.clock()
        if self._tty:
            self.stream.write("\r" + self.status() + "\x1b[K")
            self.stream.flush()
            self._dirty = True
        else:
            self.stream.write(f"{self.status()}{' | ' + last if last else ''}\n")
            self.stream.flush()

    def note(self, text: str) -> None:
        """Print ``text`` on a line of its own (above the status line)."""
        if not self.enabled:
            return
        if self._dirty:
            self.stream.write("\r\x1b[K")
            self._dirty = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the status line."""
        if self.enabled and self._dirty:
            self.stream.write("\n")
            self.stream.flush()
            self._dirty = False
