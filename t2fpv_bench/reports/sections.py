"""The report's tables: the paper's Table III layout, medians and miss rate, ego against
detections, missing-history slices, history error (and by the place of the missing point), the
dataset card and provenance; the per-agent errors they share (:class:`AgentCache`).  The
effect of a corrector is :mod:`~t2fpv_bench.reports.corrector_effect`'s."""

from __future__ import annotations

from typing import Any

import numpy as np

from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.agents import (
    MISS_DISTANCE,
    AgentErrors,
    fold_errors,
    read_histories,
)
from t2fpv_bench.reports.html import HtmlTable
from t2fpv_bench.reports.methods import (
    Method,
    Run,
    _pm,
    _stat,
    _test,
    method_average,
)
from t2fpv_bench.reports.paper import (
    DISPLAY,
    PAPER_TABLE_II,
    PAPER_TABLE_III,
    corrector_name,
    faithful_cell,
)
from t2fpv_bench.reports.table3 import Cell, table3_layout
from t2fpv_bench.tables import Table

#: What each resampling unit of :data:`~t2fpv_bench.reports.agents.CLUSTERS` resamples, as
#: the CoFE table's note says it.
UNIT_TEXT = {"block": "8 s time blocks of test windows (all rows whose window starts in the "
                      "same 8 s of a raw file)",
             "pedestrian": "pedestrian identities (all rows of one agent of a raw file)",
             "scene": "test scenes (rows of one ego and window)"}


def table3_layout_tables(methods: list[Method]) -> list[HtmlTable]:
    """The paper's Table III layout (:func:`~t2fpv_bench.reports.table3.table3_layout`), one
    table per profile: predictor rows, imputer x CoFE columns, our average over the folds
    every seed finished (marked when not all five) and the paper's row under each of its
    predictors."""
    out = []
    for profile in dict.fromkeys(m.profile for m in methods):
        cells = []
        for m in (m for m in methods if m.profile == profile):
            a, d = method_average(m, _test("min_ade")), method_average(m, _test("min_fde"))
            cells.append(Cell(m.predictor, m.imputer, m.corrector, a[0], d[0],
                              tuple(m.common_folds), faithful_cell(m.runs[0].record)))
        t, paper_rows = table3_layout(cells, f"Table III layout (profile {profile}): "
                                      "minADE/minFDE, mean over seeds")
        out.append(HtmlTable(t, id=f"table3-{profile}", paper_rows=paper_rows))
    return out


def table3_tables(methods: list[Method]) -> list[HtmlTable]:
    """The per-fold detail of Table III, per predictor (and profile): rows imputer x corrector
    setting (none, CoFE, another corrector), columns the five folds and the average as
    ``minADE / minFDE`` (± std over seeds); per imputer and column the lowest minADE of its
    corrector settings in bold (when it has two or more); the paper's average beside."""
    out = []
    keys = list(dict.fromkeys((m.predictor, m.profile) for m in methods))
    for pred, profile in keys:
        ms = [m for m in methods if m.predictor == pred and m.profile == profile]
        cols = ["imputer", "corrector", "seeds", *FOLDS, "Avg", "paper Avg"]
        name = DISPLAY.get(pred, pred)
        t = Table(cols, title=f"{name} (profile {profile}) per fold: minADE / minFDE, metres",
                  align=["l", "l", *["r"] * (len(cols) - 2)])
        ades: list[list[float | None]] = []
        for m in ms:
            cells, row_ade = [], []
            for f in FOLDS:
                a = _stat(m.fold_values(f, _test("min_ade")))
                d = _stat(m.fold_values(f, _test("min_fde")))
                cells.append("-" if a[0] is None else f"{_pm(*a)} / {_pm(*d)}")
                row_ade.append(a[0])
            a, d = method_average(m, _test("min_ade")), method_average(m, _test("min_fde"))
            star = "" if len(m.common_folds) == len(FOLDS) else "*"
            cells.append("-" if a[0] is None else f"{_pm(*a)} / {_pm(*d)}{star}")
            row_ade.append(a[0])
            cell = faithful_cell(m.runs[0].record)
            paper = PAPER_TABLE_III[cell] if cell is not None else None
            t.add(DISPLAY.get(m.imputer, m.imputer), corrector_name(m.corrector),
                  ",".join(map(str, m.seeds)), *cells,
                  "-" if paper is None else f"{paper[0]:.2f} / {paper[1]:.2f}")
            ades.append(row_ade)
        bold = set()
        for i, m in enumerate(ms):
            twin = [j for j, o in enumerate(ms) if o.imputer == m.imputer and j != i]
            for c in range(len(FOLDS) + 1):
                mine = ades[i][c]
                if mine is None:
                    continue
                if all(ades[j][c] is None or mine <= ades[j][c] for j in twin) and twin:
                    bold.add((i, 3 + c))
        if any(len(m.common_folds) != len(FOLDS) for m in ms):
            t.notes.append("* average over the folds every seed finished, not all five")
        t.notes.append("bold: per imputer, the lowest minADE of its corrector settings; ± is "
                       "the standard deviation over seeds")
        out.append(HtmlTable(t, bold=bold, id=f"table3-{pred}-{profile}"))
    return out


def summary_table(methods: list[Method]) -> Table:
    """One row per method: averages and the paper's number as printed (2 decimals, text), for
    a faithful run of a paper cell (:func:`~t2fpv_bench.reports.paper.faithful_cell`) averaged
    over all five folds only: the paper's is a 5-fold average."""
    t = Table(["method", "profile", "seeds", "folds", "minADE", "minFDE", "std ADE",
               "paper ADE", "paper FDE"], title="runs in the report (averages over folds)")
    t.align = ["l", "l", "l", "l", "r", "r", "r", "r", "r"]
    partial = False
    for m in methods:
        a, d = method_average(m, _test("min_ade")), method_average(m, _test("min_fde"))
        cell = faithful_cell(m.runs[0].record)
        paper = PAPER_TABLE_III.get(cell) if cell else None
        if paper and len(m.common_folds) != len(FOLDS):
            paper, partial = None, True
        t.add(m.label, m.profile, ",".join(map(str, m.seeds)), " ".join(m.common_folds),
              a[0], d[0], a[1], *([f"{v:.2f}" for v in paper] if paper else [None, None]))
    if partial:
        t.notes.append("the paper's numbers are 5-fold averages: shown only beside averages "
                       "over all five folds")
    return t


def _avg_over_folds(m: Method, getter: Any, folds: list[str] | None = None) -> float | None:
    """Plain mean over ``folds`` (default: the common folds) of the mean over seeds."""
    vals = []
    for f in m.common_folds if folds is None else folds:
        v = m.fold_values(f, getter)
        if len(v) != len(m.runs):
            return None
        vals.append(float(np.mean(v)))
    return float(np.mean(vals)) if vals else None


def ego_table(methods: list[Method]) -> Table:
    """Ego rows against detection rows: minADE / minFDE and counts."""
    t = Table(["method", "profile", "egos", "detections", "ego minADE", "ego minFDE",
               "det minADE", "det minFDE", "all minADE"],
              title="ego vs detections (mean over seeds, then over folds)")
    for m in methods:
        r0 = m.runs[0]
        egos = sum(int(r0.folds[f]["test"].get("num_ego") or 0) for f in m.common_folds)
        dets = sum(int(r0.folds[f]["test"].get("num_dets") or 0) for f in m.common_folds)
        t.add(m.label, m.profile, egos, dets,
              *[_avg_over_folds(m, _test(k)) for k in ("ego_min_ade", "ego_min_fde",
                                                       "det_min_ade", "det_min_fde",
                                                       "min_ade")])
    return t


def slices_table(methods: list[Method]) -> Table:
    """minADE per missing-history slice (fraction of the 8 history points missing)."""
    labels = list(next(iter(methods[0].runs[0].folds.values()))["test"].get("slices", {}))
    cols = ["method", "profile"]
    for lab in labels:
        cols += [f"{lab} n", f"{lab} minADE"]
    t = Table(cols, title="by fraction of missing history points: agents and minADE")
    for m in methods:
        r0 = m.runs[0]
        cells: list[Any] = []
        for lab in labels:
            n = sum(int(r0.folds[f]["test"]["slices"][lab]["count"]) for f in m.common_folds)
            cells += [n, _avg_over_folds(m, lambda fr, lab=lab: fr["test"]["slices"][lab][
                "min_ade"])]
        t.add(m.label, m.profile, *cells)
    return t


def _history_values(m: Method, agents: AgentCache | None, keys: list[tuple[str, str]],
                    folds: list[str] | None = None) -> tuple[list[float | None], bool]:
    """The history error of ``m`` at ``keys`` (``(stage, key)``: stage ``imputed`` or
    ``final``, key a :func:`~t2fpv_bench.metrics.history_error` key), mean over seeds, then
    over ``folds`` (default: the common folds): over detection rows from the recorded
    histories where ``agents`` and the histories are there (second value True), else the
    records' own numbers (over every row)."""
    folds = m.common_folds if folds is None else folds

    def detection() -> list[float | None] | None:
        if agents is None:
            return None
        per_fold: list[list[float | None]] = []
        for f in folds:
            seeds = []
            for r in m.runs:
                h = agents.history_errors(r, f)
                if h is None:
                    return None
                seeds.append([h[s][k] for s, k in keys])
            per_fold.append([None if any(v[i] is None for v in seeds) else
                             float(np.mean([v[i] for v in seeds])) for i in range(len(keys))])
        return [None if not per_fold or any(v[i] is None for v in per_fold) else
                float(np.mean([v[i] for v in per_fold])) for i in range(len(keys))]

    vals = detection()
    if vals is not None:
        return vals, True
    return [_avg_over_folds(m, lambda fr, s=s, k=k: fr["history_error"][s].get(k), folds)
            for s, k in keys], False


def _rows_what(over: set[bool]) -> str:
    return ("over detection rows, as impute reports it" if over == {True} else
            "over all rows, ego rows included (the run records' numbers)" if over == {False}
            else "over detection rows where the run recorded its histories, else over all "
            "rows (column 'rows')")


def history_table(methods: list[Method], agents: AgentCache | None = None) -> Table:
    """History error (mean distance to the GT history, metres) of the imputed history and of
    the final one (after the corrector), over all points and over the missing ones, with one
    definition: over the detection rows, as `impute` reports it
    (:func:`~t2fpv_bench.metrics.detection_history_error`), computed from the runs' recorded
    histories (needs ``agents``).  Without them, or for a run that recorded no histories, the
    record's own numbers are shown, which average over every row (ego rows included), and the
    title says so."""
    keys = [(s, k) for s in ("imputed", "final") for k in ("all", "missing")]
    rows = [(m, *_history_values(m, agents, keys)) for m in methods]
    over = {ok for *_, ok in rows}
    cols = ["method", "profile", "imputed all", "imputed missing", "final all",
            "final missing", "change (missing)"] + (["rows"] if len(over) > 1 else [])
    t = Table(cols, title=f"history error before and after correction, {_rows_what(over)} "
              "(metres; mean over seeds, then over folds)",
              align=["l", "l", *["r"] * 5, *(["l"] if len(over) > 1 else [])],
              signed=["change (missing)"])
    for m, vals, ok in rows:
        change = None if vals[1] is None or vals[3] is None else vals[3] - vals[1]
        extra = [("detections" if ok else "all")] if len(over) > 1 else []
        t.add(m.label, m.profile, *vals, change, *extra)
    if over != {True}:
        t.notes.append("over all rows the 'all' columns are diluted by the ego rows (complete "
                       "histories); pass --dataset, with runs that recorded histories/, for "
                       "the detection rows")
    return t


#: Where a missing point lies in its row (:func:`~t2fpv_bench.metrics.history_positions`).
POSITION_KEYS = {"before_first": "before first", "between": "between",
                 "after_last": "after last"}


def position_table(methods: list[Method], agents: AgentCache | None = None) -> Table:
    """History error of the missing points by where they lie in their row (before the first
    observed point, inside a gap, after the last one): imputed, final (after the corrector)
    and the change, for every method with a corrector, per fold and (over two or more folds)
    averaged as :func:`history_table` averages (fold ``Avg``)."""
    keys = [(s, k) for k in POSITION_KEYS for s in ("imputed", "final")]
    rows = []
    for m in (m for m in methods if m.cofe):
        folds = m.common_folds
        rows += [(m, f, *_history_values(m, agents, keys, [f])) for f in folds]
        if len(folds) > 1:
            rows.append((m, "Avg", *_history_values(m, agents, keys)))
    over = {ok for *_, ok in rows}
    cols = ["method", "profile", "fold"] + [f"{name} {what}" for name in POSITION_KEYS.values()
                                            for what in ("imputed", "final", "change")]
    t = Table(cols + (["rows"] if len(over) > 1 else []),
              title="history error of the missing points by their place in the row, before and "
              f"after correction, {_rows_what(over or {True})} (metres; mean over seeds; Avg: "
              "then over folds)",
              align=["l", "l", "l", *["r"] * 9, *(["l"] if len(over) > 1 else [])],
              signed=[c for c in cols if c.endswith(" change")])
    for m, fold, vals, ok in rows:
        cells: list[Any] = []
        for i in range(0, len(vals), 2):
            imp, fin = vals[i], vals[i + 1]
            cells += [imp, fin, None if imp is None or fin is None else fin - imp]
        t.add(m.label, m.profile, fold, *cells, *([("detections" if ok else "all")]
                                                 if len(over) > 1 else []))
    t.notes.append("before first: missing points before the row's first observed one "
                   "(extrapolated backwards); between: inside a gap; after last: after its "
                   "last observed point (extrapolated forwards)")
    return t


def errors_table(methods: list[Method], miss: dict[str, float | None]) -> Table:
    """Means, medians and the miss rate at 2 m (share of agents whose minFDE is over 2 m)."""
    t = Table(["method", "profile", "minADE", "minFDE", "median ADE", "median FDE",
               f"miss rate @{MISS_DISTANCE:g} m"],
              title="means, medians and miss rate (mean over seeds, then over folds)")
    for m in methods:
        t.add(m.label, m.profile,
              *[_avg_over_folds(m, _test(k)) for k in ("min_ade", "min_fde", "median_ade",
                                                       "median_fde")], miss.get(m.key))
    if not miss:
        t.notes.append("the miss rate needs the per-agent errors: pass --dataset")
    return t


class AgentCache:
    """Per-agent errors and recorded histories of (run, fold), each read or computed once."""

    def __init__(self, dataset: Any):
        self.dataset = dataset
        self._cache: dict[tuple[str, str], AgentErrors] = {}
        self._histories: dict[tuple[str, str], dict[str, np.ndarray] | None] = {}
        self._history_errors: dict[tuple[str, str], dict[str, dict[str, float | None]] | None] = {}

    def get(self, run: Run, fold: str) -> AgentErrors:
        key = (str(run.dir), fold)
        if key not in self._cache:
            split = self.dataset.split(fold, "test").scored(run.folds[fold].get("scored_subset"))
            self._cache[key] = fold_errors(run.dir, run.folds[fold], split)
        return self._cache[key]

    def histories(self, run: Run, fold: str) -> dict[str, np.ndarray] | None:
        """The run's recorded histories of ``fold`` (:func:`~t2fpv_bench.reports.agents.
        read_histories`), or None."""
        key = (str(run.dir), fold)
        if key not in self._histories:
            split = self.dataset.split(fold, "test").scored(run.folds[fold].get("scored_subset"))
            self._histories[key] = read_histories(run, fold, split.num_agents)
        return self._histories[key]

    def history_errors(self, run: Run, fold: str) -> dict[str, dict[str, float | None]] | None:
        """``{"imputed" | "final": detection_history_error(...)}`` of the run's recorded
        histories of ``fold`` (:func:`~t2fpv_bench.metrics.detection_history_error`: over the
        detection rows), or None when it recorded none."""
        from t2fpv_bench.metrics import detection_history_error

        key = (str(run.dir), fold)
        if key not in self._history_errors:
            hist = self.histories(run, fold)
            errors = None
            if hist is not None:
                a = self.dataset.split(fold, "test").scored(
                    run.folds[fold].get("scored_subset")).arrays
                errors = {s: detection_history_error(hist[s], a["gt_hist"], a["valid"],
                                                     a["is_ego"]) for s in ("imputed", "final")}
            self._history_errors[key] = errors
        return self._history_errors[key]


def miss_rates(methods: list[Method], agents: AgentCache) -> dict[str, float | None]:
    """Miss rate per method: mean over seeds, then over the common folds."""
    out = {}
    for m in methods:
        per_fold = [float(np.mean([agents.get(r, f).miss_rate() for r in m.runs]))
                    for f in m.common_folds]
        out[m.key] = float(np.mean(per_fold)) if per_fold else None
    return out


def card_tables(dataset: Any) -> list[Table]:
    """The dataset card: test-split statistics beside the paper's Table IV, detection and
    tracking quality beside Table II (blank for datasets built before Table II was measured)."""
    from t2fpv_bench.card.split_card import PAPER_TABLE_IV

    stats = dataset.stats
    t4 = Table(["fold", "egos", "paper egos", "detections", "paper dets", "det history error",
                "paper Det MSE", "FPV error rate", "paper FPV rate"],
               title="test splits beside the paper's Table IV")
    t2 = Table(["fold", "AP_2D", "paper AP_2D", "AP_BEV", "paper AP_BEV", "AMOTA",
                "paper AMOTA", "AMOTP (m)", "paper AMOTP", "MOTA", "IDF1", "ID switches"],
               title="detection and tracking quality (ours, simulated perception) beside the "
               "paper's Table II")
    for f in FOLDS:
        s = stats.get(f, {}).get("test", {})
        p = PAPER_TABLE_IV[f]
        t4.add(f, s.get("num_ego"), p["num_ego"], s.get("num_dets"), p["num_dets"],
               s.get("det_hist_ade"), p["det_hist_ade"], s.get("fpv_error_rate"),
               p["fpv_error_rate"])
        q = PAPER_TABLE_II[f]
        t2.add(f, s.get("ap_2d"), q["ap_2d"], s.get("ap_bev"), q["ap_bev"], s.get("amota"),
               q["amota"], s.get("amotp"), q["amotp"], s.get("mota"), s.get("idf1"),
               s.get("id_switches"))
    return [t4, t2]


def provenance_table(runs: list[Run]) -> Table:
    """Per run: code, environment, profile, seed, wall time."""
    t = Table(["run", "status", "seed", "profile", "version", "git commit", "python", "torch",
               "numpy", "device", "threads", "folds", "train s", "test s"],
              title="provenance", digits=1)
    for r in runs:
        rec = r.record
        code, env = rec["code"], rec["environment"]
        commit = str(code.get("git_commit") or "-")[:12] + (" (dirty)" if code.get(
            "git_dirty") else "")
        t.add(rec["run"], rec["status"], rec["seed"], rec["profile"]["name"],
              code.get("package_version"), commit, env.get("python"), env.get("torch"),
              env.get("numpy"), rec.get("device", env.get("device")), env.get("threads"),
              " ".join(r.folds), float(sum(f["train_time_s"] for f in r.folds.values())),
              float(sum(f["test_time_s"] for f in r.folds.values())))
    return t
