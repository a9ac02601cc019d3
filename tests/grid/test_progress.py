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
    p = GridProgress(["a", "b", "c"], tasks=6, stream=out, clock=clock, records=2)
    assert p.eta() is None and "ETA --" in p.status()
    p.started(None, "imputer x fold eth")
    p.started("a", "a fold eth")
    p.started("b", "b fold eth")
    assert p.counts() == {"done": 0, "running": 2, "failed": 0, "left": 1, "finished": 0,
                          "total": 6}
    clock.t += 30
    p.finished_task(None, "imputer x fold eth", None, 30.0)
    p.finished_task("a", "a fold eth", None, 10.0)
    assert p.eta() == 30.0 / 2 * 2  # 2 of 4 imputer/fold tasks left; records weigh nothing
    p.started("a", "a (record)")
    p.cell_done("a")
    p.finished_task("a", "a (record)", None, 0.5, record=True)
    assert p.eta() == 30.0 / 2 * 2
    p.finished_task("b", "b fold eth", "boom", 1.0)
    c = p.counts()
    assert (c["done"], c["running"], c["failed"], c["left"]) == (1, 0, 1, 1)
    text = out.getvalue()
    assert "grid: FAILED b fold eth: boom" in text
    lines = [ln for ln in text.splitlines() if ln.startswith("grid: cells")]
    assert len(lines) == 8  # one per started and per finished task (no terminal: no rewriting)
    assert lines[0].endswith("| started imputer x fold eth")
    assert "tasks 2/6" in lines[4] and "ETA 30s" in lines[4]
    assert lines[6].startswith("grid: cells 1 done") and "finished a (record)" in lines[6]
    assert "\r" not in text


def test_eta_and_done_when_every_task_finished_or_dropped():
    clock, out = Clock(), io.StringIO()
    p = GridProgress(["a", "b"], tasks=4, stream=out, clock=clock, records=2)
    p.started("a", "a fold eth")
    clock.t += 10
    p.finished_task("a", "a fold eth", "boom", 10.0)
    p.dropped(record=True)  # a's record will not run
    p.dropped()  # nor b's fold (its imputer failed)
    assert p.counts()["total"] == 2 and p.eta() == 0.0
    p.started("b", "b (record)")
    p.cell_done("b")
    p.finished_task("b", "b (record)", None, 0.1, record=True)
    last = out.getvalue().splitlines()[-1]
    assert "tasks 2/2" in last and "done in 10s" in last and "ETA" not in last
    # a resumed grid with every fold finished has only records left: nothing to estimate
    resumed = GridProgress(["a"], tasks=1, stream=io.StringIO(), clock=clock, records=1)
    assert resumed.eta() == 0.0 and "ETA 0s" in resumed.status()


def test_tick_prints_a_heartbeat_off_a_terminal():
    clock, out = Clock(), io.StringIO()
    p = GridProgress(["a"], tasks=2, stream=out, clock=clock, records=1, heartbeat=60)
    p.started("a", "a fold eth")
    clock.t += 59
    p.tick()
    assert len(out.getvalue().splitlines()) == 1  # not yet
    clock.t += 1
    p.tick()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and lines[1].endswith("| running") and "1m00s elapsed" in lines[1]


def test_disabled_prints_nothing():
    out = io.StringIO()
    p = GridProgress(["a"], tasks=1, stream=out, enabled=False)
    p.started("a")
    p.finished_task("a", "a fold eth", "boom", 1.0)
    p.close()
    assert out.getvalue() == ""


def test_format_seconds():
    assert [format_duration(s) for s in (40, 750, 3900)] == ["40s", "12m30s", "1h05m"]


def test_a_terminal_line_moves_every_couple_of_seconds():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    clock, out = Clock(), Tty()
    p = GridProgress(["a"], tasks=2, stream=out, clock=clock, records=1)
    assert p.wait_s == 2.0 and GridProgress(["a"], 2, io.StringIO()).wait_s == 60.0
    p.started("a", "a fold eth")
    clock.t += 2
    p.tick()
    assert out.getvalue().split("\r")[-1].startswith("grid: cells 0 done, 1 running")
    assert "2s elapsed" in out.getvalue().split("\r")[-1]
