"""The progress display: cell counts, tasks, ETA from the finish rate, lines off a terminal."""

from __future__ import annotations

import io

from t2fpv_bench.grid.progress import GridProgress
from t2fpv_bench.tables import format_duration


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_counts_eta_and_lines():
    clock, out = Clock(), io.StringIO()
    p = GridProgress(["a", "b", "c"], tasks=6, stream=out, clock=clock)
    assert p.eta() is None and "ETA --" in p.status()
    p.started(None)
    p.started("a")
    p.started("b")
    assert p.counts() == {"done": 0, "running": 2, "failed": 0, "left": 1, "finished": 0,
                          "total": 6}
    clock.t += 30
    p.finished_task(None, "imputer x fold eth", None, 30.0)
    p.finished_task("a", "a fold eth", None, 10.0)
    assert p.eta() == 30.0 / 2 * 4
    p.cell_done("a")
    p.finished_task("b", "b fold eth", "boom", 1.0)
    c = p.counts()
    assert (c["done"], c["running"], c["failed"], c["left"]) == (1, 0, 1, 1)
    text = out.getvalue()
    assert "grid: FAILED b fold eth: boom" in text
    lines = [ln for ln in text.splitlines() if ln.startswith("grid: cells")]
    assert len(lines) == 3  # one per finished task (not a terminal: no rewriting)
    assert "tasks 2/6" in lines[1] and "ETA 1m00s" in lines[1]
    assert "\r" not in text


def test_disabled_prints_nothing():
    out = io.StringIO()
    p = GridProgress(["a"], tasks=1, stream=out, enabled=False)
    p.started("a")
    p.finished_task("a", "a fold eth", "boom", 1.0)
    p.close()
    assert out.getvalue() == ""


def test_format_seconds():
    assert [format_duration(s) for s in (40, 750, 3900)] == ["40s", "12m30s", "1h05m"]
