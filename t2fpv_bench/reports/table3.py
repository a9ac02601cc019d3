"""The paper's Table III layout, shared by the leaderboard and the report: one row per
predictor, one column per imputer without and with CoFE (the paper's order first), every cell
our ``minADE/minFDE`` average over folds, and under each predictor that the paper has a row
of, the paper's own 5-fold averages as printed (2 decimals) in a row marked ``paper``.

An average over fewer than the five folds carries :data:`PARTIAL_MARK` in its cell and a note
says over which folds, so that it is never read as the paper's 5-fold average.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.paper import DISPLAY, PAPER_TABLE_III
from t2fpv_bench.tables import Table

#: Mark of an average over only some folds.
PARTIAL_MARK = "*"
#: The paper's predictors (rows) and imputers (columns), in its order.
PAPER_PREDICTORS = ("vrnn", "avrnn", "sgnet")
PAPER_IMPUTERS = ("linear", "smooth", "naomi")
#: Marker of the paper's rows in the table's ``source`` column.
PAPER_ROW = "paper"
#: Predictors the paper has a row of.
PAPER_TABLE_III_PREDICTORS = frozenset(k[0] for k in PAPER_TABLE_III)


@dataclass(frozen=True)
class Cell:
    """One method's averages for the layout: ``predictor`` and ``imputer`` are labels (a
    built-in's name, or a plugin label with options), ``corrector`` None, ``cofe`` or another
    corrector's label; ``paper`` the Table III cell it reproduces, if any."""

    predictor: str
    imputer: str
    corrector: str | None
    min_ade: float | None
    min_fde: float | None
    folds: tuple[str, ...]
    paper: tuple[str, str, bool] | None = None


def _order(names: Sequence[str], first: Sequence[str]) -> list[str]:
    names = list(dict.fromkeys(names))
    return [n for n in first if n in names] + [n for n in names if n not in first]


def _column_name(imputer: str, corrector: str | None) -> str:
    name = DISPLAY.get(imputer, imputer)
    if corrector is None:
        return name
    return f"{name}+{DISPLAY.get(corrector, corrector)}"


def table3_layout(cells: Sequence[Cell], title: str, digits: int = 3) -> tuple[Table, list[int]]:
    """The layout of ``cells`` and the indices of its paper rows.  Columns: ``predictor``,
    ``source`` (``ours`` or ``paper``), then every (imputer, corrector) present (all the
    paper's imputer x CoFE columns once a paper predictor is shown, as in the paper); a missing
    value is None."""
    preds = _order([c.predictor for c in cells], PAPER_PREDICTORS)
    paper_shown = any(p in PAPER_TABLE_III_PREDICTORS for p in preds)
    imps = _order([*(PAPER_IMPUTERS if paper_shown else ()), *(c.imputer for c in cells)],
                  PAPER_IMPUTERS)
    corrs = {(c.imputer, c.corrector) for c in cells}
    columns: list[tuple[str, str | None]] = []
    for imp in imps:
        present = {c for i, c in corrs if i == imp}
        base = [None, "cofe"] if imp in PAPER_IMPUTERS and paper_shown else [
            c for c in (None, "cofe") if c in present]
        columns += [(imp, c) for c in base]
        columns += [(imp, c) for c in sorted(c for c in present if c not in (None, "cofe"))]
    table = Table(["predictor", "source", *[_column_name(i, c) for i, c in columns]],
                  title=title, digits=digits)
    table.align = ["l", "l", *["r"] * len(columns)]
    by_key = {(c.predictor, c.imputer, c.corrector): c for c in cells}
    paper_rows: list[int] = []
    partial: set[tuple[str, ...]] = set()
    for pred in preds:
        row: list[str | None] = []
        for imp, corr in columns:
            c = by_key.get((pred, imp, corr))
            if c is None or c.min_ade is None or c.min_fde is None:
                row.append(None)
                continue
            mark = "" if tuple(c.folds) == FOLDS else PARTIAL_MARK
            if mark:
                partial.add(tuple(c.folds))
            row.append(f"{c.min_ade:.{digits}f}/{c.min_fde:.{digits}f}{mark}")
        table.add(DISPLAY.get(pred, pred), "ours", *row)
        if pred in PAPER_TABLE_III_PREDICTORS:
            paper = []
            for imp, corr in columns:
                v = PAPER_TABLE_III.get((pred, imp, corr == "cofe")) if corr in (
                    None, "cofe") else None
                paper.append(None if v is None else f"{v[0]:.2f}/{v[1]:.2f}")
            paper_rows.append(len(table.rows))
            table.add(DISPLAY.get(pred, pred), PAPER_ROW, *paper)
    for folds in sorted(partial):
        table.notes.append(f"{PARTIAL_MARK} average over {', '.join(folds)} only; the paper's "
                           "rows are 5-fold averages")
    table.notes.append("cells: minADE/minFDE (K = 20, metres), the plain average over folds; "
                       "paper rows: the paper's Table III as printed (its own dataset)")
    return table, paper_rows
