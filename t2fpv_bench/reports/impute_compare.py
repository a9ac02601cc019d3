"""Two impute directories compared: the paired change in the missing-point history error.

Run A is the baseline (e.g. ``impute --imputer linear --out A``), run B the candidate (``impute
--imputer linear --corrector egofix --out B``), on the same dataset.  Per fold, over the missing
points of the test detection rows (and apart over those before the first, between, and after
the last observed point of their row), the error of B's final history against A's: the
absolute change ``b - a`` (m) and the relative change ``b / a - 1``, both against A.

The rows must be the same in both runs (the same agent ids, in the same order, with the same
missing points); they are checked, not assumed.  The 95 % interval is a percentile bootstrap
over clusters of rows (:data:`~t2fpv_bench.reports.agents.CLUSTERS`, default 8 s time blocks):
each draw takes the fold's clusters with replacement and computes both runs' means over the
same drawn points, so the interval is that of a paired difference.  A position is a subset of
the missing points: its draws are those of the missing points (clusters without such a point
add nothing to it), so every row of the table sees the same draws.  The average is the plain
mean over folds of each run's fold means (the fold average ``impute`` prints), its relative
change that of the two averages; its draws resample every fold independently.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.errors import BenchError
from t2fpv_bench.metrics import POSITIONS
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.agents import (
    BOOTSTRAP_SAMPLES,
    BOOTSTRAP_SEED,
    CLUSTERS,
    DEFAULT_CLUSTER,
    LEVEL,
    check_level,
    cluster_sums,
    level_label,
    percentile_interval,
    resampled_sums,
)
from t2fpv_bench.reports.sections import UNIT_TEXT
from t2fpv_bench.runs.impute_dir import KEY_ARRAYS, ImputeRun, read_impute_run
from t2fpv_bench.tables import Table, plural

#: The points compared: every missing point, then the missing points by position.
PARTS = ("missing", *POSITIONS[1:])
#: Below this many clusters a fold's interval is flagged as rough.
FEW_CLUSTERS = 20
#: Per part, the bootstrap draws [samples] of run A's and run B's mean error.
Draws = dict[str, tuple[np.ndarray, np.ndarray]]


class CompareError(BenchError):
    """Two impute directories that cannot be compared."""


def compare_imputations(dir_a: str | Path, dir_b: str | Path, folds: list[str] | None = None,
                        unit: str = DEFAULT_CLUSTER, samples: int = BOOTSTRAP_SAMPLES,
                        seed: int = BOOTSTRAP_SEED, level: float = LEVEL) -> dict[str, Any]:
    """The paired change from run A (``dir_a``, the baseline) to run B in the missing-point
    history error of their final histories, per fold (``folds``, default: every fold both
    finished) and on average, with bootstrap intervals resampling ``unit`` clusters.

    Returns ``{"a", "b": {dir, label, plugins, plugin_options, profile, seed}, "dataset",
    "unit", "level", "samples", "bootstrap_seed", "folds": {fold: {rows, points, clusters,
    parts}}, "average": {folds, all_folds, parts} | None, "left_out": {"a": [...], "b":
    [...]}}`` (``left_out``: the folds finished in one run only).  ``parts`` maps each of
    :data:`PARTS` to ``{points, a, b, change: {mean, lo, hi}, relative: {mean, lo, hi}}``
    (``a``, ``b``: mean errors in metres; ``relative``: ``b / a - 1``; None where there is no
    such point; ``lo``/``hi`` None when no draw has one).
    """
    if unit not in CLUSTERS:
        raise CompareError(f"unknown resampling unit {unit!r}: expected one of "
                           f"{', '.join(CLUSTERS)}")
    check_level(level)
    a, b = read_impute_run(dir_a), read_impute_run(dir_b)
    hashes = [r.identity["dataset"]["content_hash"] for r in (a, b)]
    if hashes[0] != hashes[1]:
        raise CompareError(f"{a.dir} and {b.dir} were scored on different datasets "
                           f"({hashes[0][:12]} and {hashes[1][:12]}); compare runs of one "
                           "dataset")
    chosen = _folds(a, b, folds)
    rng = np.random.default_rng(seed)
    out_folds: dict[str, Any] = {}
    draws: dict[str, Draws] = {}
    for fold in chosen:
        out_folds[fold], draws[fold] = _fold(a, b, fold, unit, samples, rng, level)
    return {
        "a": _describe(a), "b": _describe(b), "dataset": a.identity["dataset"],
        "unit": unit, "level": level, "samples": samples, "bootstrap_seed": seed,
        "folds": out_folds,
        "average": _average(out_folds, draws, level) if len(chosen) > 1 else None,
        "left_out": {"a": [f for f in a.folds if f not in b.folds],
                     "b": [f for f in b.folds if f not in a.folds]},
    }


def _folds(a: ImputeRun, b: ImputeRun, folds: list[str] | None) -> list[str]:
    """The folds compared: ``folds`` (each finished in both runs), else every fold both
    finished, in :data:`FOLDS` order."""
    if folds:
        for fold in dict.fromkeys(folds):
            for run in (a, b):
                if fold not in run.folds:
                    raise CompareError(f"fold {fold}: not finished in {run.dir} (it has "
                                       f"{', '.join(run.folds) or 'no fold'})")
        return [f for f in FOLDS if f in folds]
    common = [f for f in FOLDS if f in a.folds and f in b.folds]
    if not common:
        raise CompareError(f"{a.dir} ({', '.join(a.folds) or 'no fold'}) and {b.dir} "
                           f"({', '.join(b.folds) or 'no fold'}) have no finished fold in "
                           "common")
    return common


def _check_paired(a: ImputeRun, b: ImputeRun, fold: str, ea: dict[str, np.ndarray],
                  eb: dict[str, np.ndarray], unit: str) -> None:
    """Refuse two errors files whose rows are not the same agents with the same missing points
    and the same ``unit`` clusters."""
    where = f"fold {fold}: {a.dir} and {b.dir}"
    if ea["raw_file"].shape != eb["raw_file"].shape:
        raise CompareError(f"{where} hold different detection rows ({ea['raw_file'].size:,} "
                           f"and {eb['raw_file'].size:,}); compare runs of the same rows")
    differ = np.zeros(ea["raw_file"].shape, dtype=bool)
    for key in KEY_ARRAYS:
        differ |= ea[key] != eb[key]
    if differ.any():
        i = int(np.argmax(differ))
        ids = [", ".join(f"{k}={e[k][i]!r}" if k == "raw_file" else f"{k}={int(e[k][i])}"
                         for k in KEY_ARRAYS) for e in (ea, eb)]
        raise CompareError(f"{where} hold different detection rows ({int(differ.sum()):,} "
                           f"differ; the first, row {i}: ({ids[0]}) and ({ids[1]}))")
    if not np.array_equal(ea["position"], eb["position"]):
        i = int(np.argmax((ea["position"] != eb["position"]).any(axis=1)))
        raise CompareError(f"{where} have different missing points in row {i}; compare runs "
                           "of the same dataset rows")
    if not np.array_equal(ea[unit], eb[unit]):
        raise CompareError(f"{where} assign the rows different {unit} clusters (written by "
                           "different versions?); rerun the older one")


def _fold(a: ImputeRun, b: ImputeRun, fold: str, unit: str, samples: int,
          rng: np.random.Generator, level: float) -> tuple[dict[str, Any], Draws]:
    """One fold's comparison, and its draws of both runs' means."""
    ea, eb = a.errors(fold), b.errors(fold)
    _check_paired(a, b, fold, ea, eb, unit)
    position = ea["position"]
    missing = position > 0
    pos = position[missing]  # [P] the missing points, row by row
    err_a, err_b = ea["final"][missing], eb["final"][missing]
    cluster = np.broadcast_to(ea[unit][:, None], position.shape)[missing]
    masks = [np.ones(pos.shape, dtype=bool), *(pos == code for code in
                                                range(1, len(POSITIONS)))]
    # per part: the summed error of A, of B, and the count, per cluster; the same draws for all
    values = np.stack([v for m in masks for v in (err_a * m, err_b * m, m.astype(float))])
    sums = cluster_sums(values, cluster)  # [12, C]: the clusters that hold a missing point
    boot = resampled_sums(sums, rng, samples) if pos.size else None
    parts, part_draws = {}, {}
    for j, (name, m) in enumerate(zip(PARTS, masks, strict=True)):
        if boot is None:
            da = db = np.full(samples, np.nan)
        else:
            with np.errstate(invalid="ignore", divide="ignore"):
                da, db = boot[:, 3 * j] / boot[:, 3 * j + 2], boot[:, 3 * j + 1] / boot[
                    :, 3 * j + 2]
        n = int(m.sum())
        mean_a = float(err_a[m].mean()) if n else None
        mean_b = float(err_b[m].mean()) if n else None
        parts[name] = {"points": n, "a": mean_a, "b": mean_b,
                       **_changes(mean_a, mean_b, da, db, level)}
        part_draws[name] = (da, db)
    return ({"rows": int(position.shape[0]), "points": int(pos.size), "clusters": sums.shape[1],
             "parts": parts}, part_draws)


def _changes(mean_a: float | None, mean_b: float | None, da: np.ndarray, db: np.ndarray,
             level: float) -> dict[str, Any]:
    """``change`` (``b - a``) and ``relative`` (``b / a - 1``) with their intervals from the
    paired draws ``da``, ``db`` [samples] of both means."""
    if mean_a is None or mean_b is None:
        return {"change": None, "relative": None}
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(da > 0, db / da - 1.0, np.nan)

    def entry(mean: float, d: np.ndarray) -> dict[str, Any]:
        ci = percentile_interval(d, level)
        return {"mean": mean, "lo": None if ci is None else ci[0],
                "hi": None if ci is None else ci[1]}

    relative = mean_b / mean_a - 1.0 if mean_a > 0 else None
    return {"change": entry(mean_b - mean_a, db - da),
            "relative": None if relative is None else entry(relative, rel)}


def _average(folds: dict[str, Any], draws: dict[str, Draws], level: float) -> dict[str, Any]:
    """The comparison of the plain fold averages of both runs."""
    parts = {}
    for name in PARTS:
        entries = [folds[f]["parts"][name] for f in folds]
        if any(e["a"] is None for e in entries):
            parts[name] = {"points": sum(e["points"] for e in entries), "a": None, "b": None,
                           "change": None, "relative": None}
            continue
        mean_a = float(np.mean([e["a"] for e in entries]))
        mean_b = float(np.mean([e["b"] for e in entries]))
        da = np.mean(np.stack([draws[f][name][0] for f in folds]), axis=0)
        db = np.mean(np.stack([draws[f][name][1] for f in folds]), axis=0)
        parts[name] = {"points": sum(e["points"] for e in entries), "a": mean_a, "b": mean_b,
                       **_changes(mean_a, mean_b, da, db, level)}
    return {"folds": list(folds), "all_folds": len(folds) == len(FOLDS), "parts": parts}


def _describe(run: ImputeRun) -> dict[str, Any]:
    ident = run.identity
    return {"dir": str(run.dir), "label": run.label, "plugins": ident["plugins"],
            "plugin_options": ident.get("plugin_options"),
            "profile": ident["profile"]["name"], "seed": ident["seed"]}


def _interval(entry: dict[str, Any] | None, scale: float = 1.0, unit: str = "") -> str:
    """``+0.123 [+0.100, +0.150]`` (``scale`` 100 and ``unit`` `` %`` for a relative change)."""
    if entry is None:
        return "-"
    digits = 1 if scale != 1 else 3

    def num(v: float | None) -> str:
        return "?" if v is None else f"{scale * v:+.{digits}f}"

    return f"{num(entry['mean'])}{unit} [{num(entry['lo'])}, {num(entry['hi'])}]"


def comparison_tables(result: dict[str, Any]) -> list[Table]:
    """The comparison as two tables: the missing points per fold and on average, then the
    same split by position."""
    a, b = result["a"], result["b"]
    head = (f"B = {b['label']} ({b['dir']}) against A = {a['label']} ({a['dir']}), missing "
            f"points of the test detection rows, dataset {result['dataset']['content_hash'][:12]}")
    rows = [(f, r, r["clusters"]) for f, r in result["folds"].items()]
    if result["average"] is not None:
        label = "5-fold average" if result["average"]["all_folds"] else "average"
        rows.append((label, result["average"], None))
    main = Table(["fold", "points", "clusters", "A (m)", "B (m)", "change (m)", "relative"],
                 title=f"history error: {head}; mean [{level_label(result['level'])} interval]")
    split = Table(["fold", "position", "points", "A (m)", "B (m)", "change (m)", "relative"],
                  title=f"history error by position: {head}",
                  align=["l", "l", "r", "r", "r", "r", "r"])
    for label, r, clusters in rows:
        e = r["parts"]["missing"]
        main.add(label, e["points"], clusters, e["a"], e["b"], _interval(e["change"]),
                 _interval(e["relative"], 100, " %"))
        for name in PARTS[1:]:
            e = r["parts"][name]
            split.add(label, name, e["points"], e["a"], e["b"], _interval(e["change"]),
                      _interval(e["relative"], 100, " %"))
    note = (f"negative: B has the lower error. Paired: every draw resamples the same "
            f"{UNIT_TEXT[result['unit']]} of both runs ({result['samples']:,} draws); relative "
            "= B / A - 1, against A")
    if result["average"] is not None:
        note += ("; the average is the plain mean of the fold means, each fold resampled "
                 "independently")
    main.notes.append(note)
    few = [f"{f} ({r['clusters']})" for f, r in result["folds"].items()
           if r["clusters"] < FEW_CLUSTERS]
    if few:
        main.notes.append(f"fewer than {FEW_CLUSTERS} clusters, so a rough interval: "
                          f"{', '.join(few)}")
    split.notes.append("a position's draws are those of the missing points above")
    for run in ("a", "b"):
        if result["left_out"][run]:
            main.notes.append(f"left out: {plural(len(result['left_out'][run]), 'fold')} "
                              f"finished in {result[run]['dir']} only "
                              f"({', '.join(result['left_out'][run])})")
    return [main, split]
