"""The grid's progress display: cells done / running / left, tasks, elapsed time and an ETA.

On a terminal one status line is rewritten in place; otherwise (a log file, CI) a line is
printed whenever a task finishes.  A failed task always gets a line of its own.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable
from typing import TextIO

from t2fpv_bench.tables import format_duration


class GridProgress:
    """Counts of a grid's cells and tasks.  ``cells``: every cell's name; ``tasks``: how many
    tasks will run (the skipped ones not included)."""

    def __init__(self, cells: Iterable[str], tasks: int, stream: TextIO | None = None,
                 enabled: bool = True, clock: Callable[[], float] = time.monotonic) -> None:
        self.cells = list(cells)
        self.total = tasks
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.clock = clock
        self.start_time = clock()
        self.finished = 0
        self.failed = 0
        self._running: dict[str, int] = {}
        self._done: set[str] = set()
        self._failed_cells: set[str] = set()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._dirty = False

    # ------------------------------------------------------------------ events
    def started(self, cell: str | None) -> None:
        """A task of ``cell`` (None: an imputer stage) started."""
        if cell is not None:
            self._running[cell] = self._running.get(cell, 0) + 1
        self._show(event=False)

    def finished_task(self, cell: str | None, label: str, error: str | None,
                      seconds: float) -> None:
        """A task ended (``error`` None: it succeeded)."""
        self.finished += 1
        if cell is not None:
            self._running[cell] -= 1
            if not self._running[cell]:
                del self._running[cell]
        if error is not None:
            self.failed += 1
            if cell is not None:
                self._failed_cells.add(cell)
            self.note(f"grid: FAILED {label}: {error}")
        self._show(event=True, last=f"{label} ({format_duration(seconds)})")

    def cell_done(self, cell: str) -> None:
        """Every task of ``cell`` succeeded and its record is written."""
        self._done.add(cell)
        self._show(event=False)

    def cell_failed(self, cell: str) -> None:
        """A task of ``cell`` failed or could not run."""
        self._failed_cells.add(cell)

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
        """Seconds left at the rate tasks have finished so far (None before the first)."""
        if not self.finished:
            return None
        elapsed = self.clock() - self.start_time
        return elapsed / self.finished * max(0, self.total - self.finished)

    def status(self) -> str:
        """The status line."""
        c = self.counts()
        eta = self.eta()
        failed = f", {c['failed']} failed" if c["failed"] else ""
        return (f"grid: cells {c['done']} done, {c['running']} running, {c['left']} left"
                f"{failed} | tasks {c['finished']}/{c['total']} | "
                f"{format_duration(self.clock() - self.start_time)} elapsed, ETA "
                f"{'--' if eta is None else format_duration(eta)}")

    # ------------------------------------------------------------------ output
    def _show(self, event: bool, last: str = "") -> None:
        if not self.enabled:
            return
        if self._tty:
            self.stream.write("\r" + self.status() + "\x1b[K")
            self.stream.flush()
            self._dirty = True
        elif event:
            self.stream.write(f"{self.status()} | finished {last}\n")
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
