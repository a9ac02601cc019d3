"""Does a better history give a better prediction?  For two methods that differ only in the
corrector (:func:`~t2fpv_bench.reports.corrector_effect.cofe_pairs`), the report splits the test
rows of each fold into those with missing history points (the rows a corrector can change) and
those with complete histories (ego rows and fully tracked detections: the same input for both
methods, so a difference there comes from the predictor having been trained on other
histories), and gives per group the paired change in history error and in minADE, with the
rank correlation of the two changes over the rows with missing points.

All differences are ``with`` minus ``against``, per test agent, over the paired seeds, with
the clustered bootstrap of :func:`~t2fpv_bench.reports.agents.bootstrap_mean`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.stats import spearmanr

from t2fpv_bench.metrics import history_distances
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.agents import bootstrap_mean, level_label
from t2fpv_bench.reports.corrector_effect import interval_text
from t2fpv_bench.reports.methods import Method, paired_runs, paired_seeds
from t2fpv_bench.reports.paper import DISPLAY, corrector_name
from t2fpv_bench.reports.sections import UNIT_TEXT
from t2fpv_bench.tables import Table


def missing_point_error(history: np.ndarray, gt_hist: np.ndarray,
                        valid: np.ndarray) -> np.ndarray:
    """Per row [A], the mean distance (metres) of ``history`` [A, 8, 2] to ``gt_hist`` over the
    row's missing points (``valid`` [A, 8] False); NaN for a row without one."""
    dist = history_distances(history, gt_hist)
    missing = ~np.asarray(valid, dtype=bool)
    n = missing.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (dist * missing).sum(axis=1) / n, np.nan)


def _fold_pair(agents: Any, runs: list[tuple[Any, Any]], fold: str, unit: str
               ) -> dict[str, Any] | None:
    """The per-row differences of one fold over the paired seeds: ``missing`` [A] (the row
    has a missing point), ``d_hist`` [S, A] and ``d_ade`` [S, A], and the rows' clusters; None
    where a run recorded no histories."""
    a_run = runs[0][0]
    split = agents.dataset.split(fold, "test").scored(a_run.folds[fold].get("scored_subset"))
    arr = split.arrays
    valid = np.asarray(arr["valid"], dtype=bool)
    d_hist, d_ade, changed = [], [], np.zeros(len(valid), dtype=bool)
    for a, b in runs:
        ha, hb = agents.histories(a, fold), agents.histories(b, fold)
        if ha is None or hb is None:
            return None
        changed |= (ha["final"] != hb["final"]).any(axis=(1, 2))
        d_hist.append(missing_point_error(hb["final"], arr["gt_hist"], valid)
                      - missing_point_error(ha["final"], arr["gt_hist"], valid))
        d_ade.append(agents.get(b, fold).ade - agents.get(a, fold).ade)
    return {"missing": ~valid.all(axis=1), "changed": changed, "d_hist": np.stack(d_hist),
            "d_ade": np.stack(d_ade), "cluster": agents.get(a_run, fold).clusters(unit)}


def history_effect(pairs: list[tuple[Method, Method]], agents: Any, unit: str
                   ) -> tuple[Table, list[dict[str, Any]]]:
    """Per corrector pair and fold (and their average): the rows with missing history points
    (count), their change in missing-point history error, their change in minADE, the change in
    minADE of the rows with complete histories, and Spearman's rho between the rows' two changes
    (mean over the paired seeds) over the rows with missing points.  Each item of the data names
    the pair (``predictor``, ``imputer``, ``profile``, ``with``, ``against``, ``seeds``) and
    holds per fold ``rows_missing``, ``rows_complete``, ``complete_changed`` (complete rows
    whose history differs between the two, e.g. under a corrector that replaces every point),
    ``hist``, ``ade_missing``, ``ade_complete`` (bootstrap results) and ``rho``; ``average``
    holds the three changes' fold averages."""
    t = Table(["predictor", "imputer", "profile", "with", "against", "fold",
               "rows with missing points", "history error change (missing points)",
               "minADE change, rows with missing points", "minADE change, complete rows",
               "Spearman rho"],
              title="does a better history give a better prediction: with minus against (m), "
              f"mean [{level_label()} interval]")
    t.align = ["l"] * 6 + ["r"] * 5
    data = []
    for against, with_ in pairs:
        seeds = paired_seeds(against, with_)
        folds: dict[str, dict[str, Any]] = {}
        parts: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {
            "hist": {}, "ade_missing": {}, "ade_complete": {}}
        for f in FOLDS:
            runs = paired_runs(against, with_, f)
            if not runs:
                continue
            got = _fold_pair(agents, runs, f, unit)
            if got is None:
                continue
            m, c = got["missing"], got["cluster"]
            parts["hist"][f] = (got["d_hist"][:, m], c[m])
            parts["ade_missing"][f] = (got["d_ade"][:, m], c[m])
            parts["ade_complete"][f] = (got["d_ade"][:, ~m], c[~m])
            rho = (float(spearmanr(got["d_hist"][:, m].mean(axis=0),
                                   got["d_ade"][:, m].mean(axis=0)).statistic)
                   if m.sum() > 2 else None)
            folds[f] = {"rows_missing": int(m.sum()), "rows_complete": int((~m).sum()),
                        "complete_changed": int((got["changed"] & ~m).sum()), "rho": rho}
        if not folds:
            continue
        boots = {k: bootstrap_mean({f: v for f, v in p.items() if v[0].size}, unit=unit)
                 for k, p in parts.items()}
        for f in folds:
            for k, b in boots.items():
                folds[f][k] = b["folds"].get(f)
        names = (DISPLAY.get(against.predictor, against.predictor),
                 DISPLAY.get(against.imputer, against.imputer), against.profile,
                 corrector_name(with_.corrector), corrector_name(against.corrector))
        for f, v in folds.items():
            t.add(*names, f, v["rows_missing"], interval_text(v["hist"]),
                  interval_text(v["ade_missing"]), interval_text(v["ade_complete"]),
                  "-" if v["rho"] is None else f"{v['rho']:+.3f}")
        touched = sum(v["complete_changed"] for v in folds.values())
        if touched:
            t.notes.append(f"{corrector_name(with_.corrector)} against "
                           f"{corrector_name(against.corrector)} ({names[0]}, {names[1]}): "
                           f"{touched:,} complete rows have another history too")
        if len(folds) > 1:
            t.add(*names, "Avg", sum(v["rows_missing"] for v in folds.values()),
                  *[interval_text(boots[k]["average"]) for k in ("hist", "ade_missing",
                                                             "ade_complete")], "-")
        data.append({"predictor": against.predictor, "imputer": against.imputer,
                     "profile": against.profile, "with": with_.corrector,
                     "against": against.corrector, "seeds": seeds, "folds": folds,
                     "average": {k: b["average"] for k, b in boots.items()}})
    t.notes.append(
        "rows with missing points: test rows with at least one missing history point (the "
        "points a corrector of missing points changes); complete rows: every other row, whose "
        "history is then the same for both methods (a note says where it is not), so their "
        "change comes from the predictor's training alone. "
        "History error change: per row, the mean distance to the GT over its missing points, "
        "with minus against. Spearman rho: between the rows' history error change and minADE "
        "change (means over the paired seeds), over the rows with missing points; positive: "
        f"rows whose history improved more also improved more. Intervals resample "
        f"{UNIT_TEXT[unit]}; Avg resamples every fold and averages the fold means")
    return t, data
