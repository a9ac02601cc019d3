"""The grid's summary: every cell's fold-average minADE / minFDE, read from its record."""

from __future__ import annotations

from typing import Any

from t2fpv_bench.grid.plan import Cell, Plan
from t2fpv_bench.grid.schedule import GridOutcome
from t2fpv_bench.metrics import fold_average
from t2fpv_bench.runs import RecordError, read_record
from t2fpv_bench.tables import Table


def cell_summary(cell: Cell, plan: Plan, outcome: GridOutcome) -> dict[str, Any]:
    """One cell: names, run directory, status, per-fold and average minADE / minFDE of its
    record over the grid's folds (``status`` is ``failed`` when a task of the cell failed in
    this grid, ``missing`` when it has no record)."""
    row: dict[str, Any] = {
        "run": cell.name, "dir": str(cell.run_dir), "imputer": cell.imputer,
        "predictor": cell.predictor, "corrector": cell.corrector, "cofe": cell.cofe,
        "seed": cell.seed,
        "status": "missing", "folds": {}, "average": None,
    }
    path = cell.run_dir / "result.json"
    if path.is_file():
        try:
            rec = read_record(path).to_dict()
        except RecordError as exc:
            row["status"] = f"unreadable: {exc}"
        else:
            row["status"] = rec["status"]
            row["folds"] = {f: {"min_ade": r["test"]["min_ade"], "min_fde": r["test"]["min_fde"]}
                            for f, r in rec["folds"].items() if f in plan.spec.folds}
            if len(row["folds"]) == len(plan.spec.folds):  # the grid's folds, all finished
                row["average"] = fold_average(row["folds"])
    if cell.name in outcome.failed_cells:
        row["status"] = "failed"
    return row


def summarize(plan: Plan, outcome: GridOutcome) -> dict[str, Any]:
    """The grid as a JSON-ready dict: output directory, profile, folds, seeds, task counts,
    failures and every cell's summary."""
    spec = plan.spec
    ran = len(outcome.results)
    return {
        "out": str(spec.out), "profile": spec.profile, "folds": list(spec.folds),
        "seeds": list(spec.seeds),
        "tasks": {"run": ran, "skipped": len(plan.skipped), "failed": len(outcome.failures)},
        "failures": [{"task": label, "error": err} for label, err in outcome.failures],
        "cells": [cell_summary(c, plan, outcome) for c in plan.cells],
    }


def summary_table(summary: dict[str, Any]) -> Table:
    """Imputer, corrector, predictor, seed, finished folds, fold-average minADE and minFDE (m)
    and status of every cell."""
    folds = summary["folds"]
    table = Table(["imputer", "corrector", "predictor", "seed", "folds", "minADE", "minFDE",
                   "status"], digits=4,
                  title=f"grid {summary['out']} ({summary['profile']} profile; average over "
                  f"{', '.join(folds)})",
                  align=["l", "l", "l", "r", "r", "r", "r", "l"])
    for c in summary["cells"]:
        avg = c["average"] or {}
        table.add(c["imputer"], c["corrector"] or "none", c["predictor"], c["seed"],
                  f"{len(c['folds'])}/{len(folds)}", avg.get("min_ade"), avg.get("min_fde"),
                  c["status"])
    failed = summary["tasks"]["failed"]
    if failed:
        table.notes.append(f"{failed} task(s) failed; run the same command again to retry "
                           "them (finished folds are kept)")
    return table


def preview_table(preview: dict[str, Any]) -> Table:
    """Per cell of :func:`~t2fpv_bench.grid.preview_grid`: names, the folds finished and those
    still to run, and the estimated time of the latter."""
    from t2fpv_bench.tables import format_duration, plural

    def when(seconds: float | None) -> str:
        return "-" if seconds is None else format_duration(seconds) if seconds else "done"

    tasks = preview["tasks"]
    table = Table(["imputer", "corrector", "predictor", "seed", "finished", "to run",
                   "estimated"],
                  title=f"grid {preview['out']} ({preview['profile']} profile, dataset "
                  f"{preview['dataset'][:12]}): not run (--dry-run)",
                  align=["l", "l", "l", "r", "l", "l", "r"])
    for c in preview["cells"]:
        table.add(c["imputer"], c["corrector"] or "none", c["predictor"], c["seed"],
                  " ".join(c["finished"]) or "-", " ".join(c["to_run"]) or "-",
                  when(c["estimated_s"]))
    table.notes.append(
        f"{plural(tasks['fold'], 'fold task')}, {plural(tasks['imputer'], 'imputer stage')} "
        f"and {plural(tasks['records'], 'record')} to run; "
        f"{plural(tasks['folds_finished'], 'fold')} already finished; " + (
            "not estimated (--no-estimate)" if preview["estimated_s"] is None else
            f"estimated {when(preview['estimated_s'])} of work on this machine (one task at "
            "a time; an imputer stage shared by cells is counted in each)"))
    return table
