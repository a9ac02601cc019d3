"""The HTML report of one run, several, or a grid's: one self-contained file.

:func:`collect_runs` finds the run records (a run directory, or a directory of run
directories); :func:`build_report` turns them into tables and figures; :func:`write_report`
renders ``report.html``.  Runs of one method (same plugins, configuration, options, profile)
over several seeds are pooled: mean ± standard deviation over seeds.

Sections: the paper's Table III layout; the CoFE effect as a paired difference over the same
test agents with a bootstrap 95 % interval; the comparison with the paper (rank agreement with
Table III and the paper's orderings, :mod:`~t2fpv_bench.reports.orderings`, for the profiles
whose complete 5-fold runs count); ego against detections; results by missing-history
slice; the history error before and after correction; medians and the miss rate at 2 m; the
dataset card beside the paper's Tables II and IV; provenance; figures (minADE per fold per
method, trajectories of chosen test scenes).  Everything per agent (miss rate, the bootstrap,
trajectories) needs the dataset (``dataset``) and the runs' predictions files.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench import __version__
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports import figures
from t2fpv_bench.reports.agents import DEFAULT_CLUSTER, read_histories
from t2fpv_bench.reports.corrector_effect import cofe_effect, cofe_pairs
from t2fpv_bench.reports.history_effect import history_effect
from t2fpv_bench.reports.html import HtmlTable, render, write_page
from t2fpv_bench.reports.methods import (
    Method,
    ReportError,
    Run,
    _stat,
    _test,
    collect_runs,
    group_methods,
    method_average,
)
from t2fpv_bench.reports.orderings import (
    Candidate,
    Measured,
    compare,
    compared,
    comparison_note,
    comparison_tables,
)
from t2fpv_bench.reports.paper import faithful_cell, table5_variant
from t2fpv_bench.reports.sections import (
    AgentCache,
    card_tables,
    ego_table,
    errors_table,
    history_table,
    miss_rates,
    position_table,
    provenance_table,
    slices_table,
    summary_table,
    table3_layout_tables,
    table3_tables,
)

#: Most methods drawn side by side in one trajectory figure.
MAX_PANELS = 6



def parse_scene(text: str) -> tuple[str, int]:
    """``FOLD:INDEX`` (a test scene) as ``(fold, index)``."""
    fold, sep, index = text.partition(":")
    if not sep or fold not in FOLDS or not index.isdigit():
        raise ReportError(f"--scene {text!r}: expected FOLD:INDEX, e.g. univ:120 (folds "
                          f"{', '.join(FOLDS)})")
    return fold, int(index)


def default_scene(dataset: Any, fold: str) -> tuple[str, int]:
    """A readable scene of ``fold``: among scenes of 3 to 6 rows, the one with the most missing
    history points (first such index on ties); else scene 0."""
    a = dataset.split(fold, "test").arrays
    start = np.asarray(a["scene_start"])
    rows = np.diff(start)
    missing = np.add.reduceat((~np.asarray(a["valid"])).sum(axis=1), start[:-1])
    score = np.where((rows >= 3) & (rows <= 6), missing, -1)
    return fold, int(np.argmax(score)) if score.max() >= 0 else 0


def scene_panels(methods: list[Method], dataset: Any, fold: str, index: int,
                 agents: AgentCache) -> tuple[list[figures.ScenePanel], list[str]]:
    """One panel per method (its smallest seed) that finished ``fold``, and notes on what
    could not be drawn."""
    from t2fpv_bench.interp import fill_linear
    from t2fpv_bench.reports.agents import load_predictions

    split = dataset.split(fold, "test")
    a = split.arrays
    if index >= split.num_scenes:
        raise ReportError(f"--scene {fold}:{index}: the {fold} test split has "
                          f"{split.num_scenes} scenes (0..{split.num_scenes - 1})")
    r0, r1 = int(a["scene_start"][index]), int(a["scene_start"][index + 1])
    obs, valid = np.asarray(a["obs"][r0:r1]), np.asarray(a["valid"][r0:r1])
    panels, notes = [], []
    for m in [m for m in methods if fold in m.common_folds][:MAX_PANELS]:
        run = min(m.runs, key=lambda r: r.seed)
        if run.folds[fold].get("scored_subset"):
            notes.append(f"{m.label}: scored a subset of the {fold} test scenes (smoke); no "
                         "scene panel.")
            continue
        pred, rows = load_predictions(run.dir, run.folds[fold], split)
        inv = np.empty_like(rows)
        inv[rows] = np.arange(len(rows))
        hist = read_histories(run, fold, split.num_agents)
        imputed = corrected = None
        if hist is not None:
            imputed = hist["imputed"][r0:r1].astype(np.float64)
            corrected = hist["final"][r0:r1].astype(np.float64) if m.cofe else None
        elif run.record["plugins"]["imputer"].get("distribution") == "t2fpv-bench" and \
                run.record["plugins"]["imputer"]["name"] == "linear":
            imputed = fill_linear(obs, valid)
        else:
            notes.append(f"{m.label}: imputed history not recorded by the run.")
        if hist is None and m.cofe:
            notes.append(f"{m.label}: corrected history not recorded by the run.")
        panels.append(figures.ScenePanel(
            label=f"{m.label} (seed {run.seed})", obs=np.where(valid[..., None], obs, np.nan),
            imputed=imputed, corrected=corrected, gt_hist=np.asarray(a["gt_hist"][r0:r1]),
            gt_fut=np.asarray(a["gt_fut"][r0:r1]), pred=np.asarray(pred[inv[r0:r1]]),
            ade=agents.get(run, fold).ade[r0:r1]))
    return panels, list(dict.fromkeys(notes))


def comparisons(methods: list[Method], cofe_data: list[dict[str, Any]]
                ) -> tuple[list[dict[str, Any]], list[str]]:
    """The comparison with the paper (:func:`~t2fpv_bench.reports.orderings.compare`) of every
    profile whose complete 5-fold methods count, CoFE's differences paired where ``cofe_data``
    (:func:`~t2fpv_bench.reports.corrector_effect.cofe_effect`'s) holds the pair of those two cells;
    and a note for each other profile with runs of the paper's cells."""
    out, notes = [], []
    for profile in dict.fromkeys(m.profile for m in methods):
        ms = [m for m in methods if m.profile == profile]
        if not compared(profile):
            if any(faithful_cell(m.runs[0].record) or table5_variant(m.runs[0].record)
                   for m in ms):
                notes.append(f"profile {profile}: {comparison_note(profile)}")
            continue
        candidates = []
        for m in ms:
            ade, fde = method_average(m, _test("min_ade")), method_average(m, _test("min_fde"))
            if ade[0] is not None and fde[0] is not None:
                candidates.append(Candidate(m.runs[0].record, Measured(
                    m.label, ade[0], fde[0], ade[1], fde[1], tuple(m.seeds)),
                    tuple(m.common_folds)))
        by_key = {m.key: m for m in ms}
        paired = {}
        for item in cofe_data:
            pair = [by_key.get(item["without"]), by_key.get(item["with"])]
            if None in pair:
                continue
            off, on = (faithful_cell(m.runs[0].record) for m in pair)
            if off and on and off[:2] == on[:2] and not off[2] and on[2]:
                paired[off[:2]] = item
        result = compare(profile, candidates, paired)
        if result is not None:
            out.append(result)
    return out, notes


def run_status_warnings(runs: list[Run]) -> list[str]:
    """One line per run whose record is not ``complete``: a ``running`` record whose process is
    gone was killed, and a ``failed`` one stopped; either way only its finished folds are
    reported."""
    out = []
    for r in runs:
        status = r.record.get("status")
        if status == "complete":
            continue
        why = ("its record still says 'running': the run was killed or is still going"
               if status == "running" else f"its status is {status!r}")
        if r.record.get("error"):
            why += f" ({r.record['error']})"
        out.append(f"{r.dir}: {why}; only its finished folds "
                   f"({', '.join(r.folds) or 'none'}) are reported")
    return out


def build_report(paths: list[str | Path], dataset: Any = None,
                 scenes: list[str] | None = None, title: str | None = None,
                 unit: str = DEFAULT_CLUSTER) -> dict[str, Any]:
    """Everything the report shows, as template context (tables, SVG figures, notes);
    ``unit`` is what the CoFE intervals resample (one of
    :data:`~t2fpv_bench.reports.agents.CLUSTERS`)."""
    runs = collect_runs(paths)
    methods = group_methods(runs)
    run_hash = runs[0].record["dataset"]["content_hash"]
    if dataset is not None and dataset.content_hash != run_hash:
        raise ReportError(f"the runs were scored on dataset {run_hash[:12]}, but {dataset.root} "
                          f"is {dataset.content_hash[:12]}")
    agents = AgentCache(dataset) if dataset is not None else None
    miss = miss_rates(methods, agents) if agents is not None else {}
    pairs = cofe_pairs(methods)
    cofe_t, cofe_data = cofe_effect(pairs, agents, unit)
    hist_t, hist_data = (history_effect(pairs, agents, unit) if agents is not None and pairs
                         else (None, []))
    hist_shown = [hist_t] if hist_t is not None and hist_t.rows else []
    present = [f for f in FOLDS if any(f in m.common_folds for m in methods)]
    bars = [(f"{m.label} ({m.profile})" if len({x.profile for x in methods}) > 1 else m.label,
             {**{f: _stat(m.fold_values(f, _test("min_ade"))) for f in m.common_folds},
              "Avg": method_average(m, _test("min_ade"))})
            for m in methods]
    with_std = any(v[1] is not None for _, values in bars for v in values.values())
    figs = [{"id": "fig-ade", "svg": figures.ade_per_fold(bars, [*present, "Avg"]),
             "caption": "minADE per test fold and its plain average over the folds every seed "
             "finished (Avg), per method; " + (
                 "error bars: standard deviation over seeds (none for a single seed)"
                 if with_std else "one seed per method, so no error bars")}]
    warnings = run_status_warnings(runs)
    if dataset is not None:
        wanted = [parse_scene(s) for s in scenes] if scenes else (
            [default_scene(dataset, max(present, key=lambda f: sum(
                f in m.common_folds for m in methods)))] if present else [])
        for fold, index in wanted:
            panels, notes = scene_panels(methods, dataset, fold, index, agents)
            if not panels:
                warnings.append(f"scene {fold}:{index}: no run finished fold {fold}")
                continue
            figs.append({"id": f"fig-scene-{fold}-{index}", "svg": figures.scene_figure(
                panels, f"test scene {fold}:{index}"), "caption": (
                f"test scene {fold}:{index}, one panel per method: each agent in its own "
                "colour, with its raw detections (x; o for the ego), imputed history (dotted), "
                "corrected history (solid, runs with a corrector), GT history and future "
                "(thick pale line, the future dashed) and its K = 20 predictions (thin lines). "
                + " ".join(notes)).strip()})
    else:
        warnings.append("no --dataset: the miss rate, the CoFE bootstrap, the trajectory "
                        "figures and the dataset card need it")
    compared_, comparison_notes = comparisons(methods, cofe_data)
    compare_t = [t for c in compared_ for t in comparison_tables(c)]
    layout = table3_layout_tables(methods)
    per_fold = table3_tables(methods)
    tables = {"ego": ego_table(methods), "slices": slices_table(methods),
              "history": history_table(methods, agents),
              "positions": position_table(methods, agents),
              "errors": errors_table(methods, miss),
              "provenance": provenance_table(runs)}
    profiles = sorted({m.profile for m in methods})
    ctx: dict[str, Any] = {
        "title": title or f"t2fpv-bench report: {len(runs)} run{'s' * (len(runs) != 1)}",
        "version": __version__,
        "subtitle": f"dataset {run_hash[:12]} ({runs[0].record['dataset']['source']}), "
                    f"profile {', '.join(profiles)}, {len(methods)} methods, seeds "
                    f"{','.join(map(str, sorted({r.seed for r in runs})))}",
        "warnings": warnings,
        "table3": [t.context() for t in layout],
        "table3_folds": [t.context() for t in per_fold],
        "cofe": HtmlTable(cofe_t, id="cofe").context() if cofe_t.rows else None,
        "history_effect": HtmlTable(hist_shown[0], id="history-effect").context()
        if hist_shown else None,
        "history_effect_data": hist_data,
        "comparison": [HtmlTable(t, id=f"compare-{i + 1}").context()
                       for i, t in enumerate(compare_t)],
        "comparison_notes": comparison_notes,
        **{k: HtmlTable(t, id=k).context() for k, t in tables.items()},
        "card": None,
        "figures": figs,
        "summary": summary_table(methods),
        "cofe_data": cofe_data,
        "comparison_data": compared_,
        "tables": [summary_table(methods), *(t.table for t in layout),
                   *(t.table for t in per_fold), *([cofe_t] if cofe_t.rows else []),
                   *hist_shown, *compare_t,
                   tables["errors"], tables["ego"], tables["slices"], tables["history"],
                   *([tables["positions"]] if tables["positions"].rows else [])],
        "configs": [{"run": r.record["run"], "json": json.dumps(
            {k: r.record[k] for k in ("plugins", "plugin_config", "plugin_options", "profile",
                                      "training", "environment") if k in r.record},
            indent=1, sort_keys=True)} for r in runs],
    }
    if dataset is not None:
        m = dataset.manifest
        ctx["card"] = {
            "hash": dataset.content_hash, "source": dataset.source,
            "builder": m.get("builder_version"), "seed": m.get("seed"),
            "params": json.dumps(m.get("params", {}), indent=1, sort_keys=True),
            "tables": [HtmlTable(t, id=f"card-{i}").context()
                       for i, t in enumerate(card_tables(dataset))]}
    return ctx


def write_report(paths: list[str | Path], out: str | Path, dataset: Any = None,
                 scenes: list[str] | None = None, title: str | None = None,
                 unit: str = DEFAULT_CLUSTER) -> dict[str, Any]:
    """Build the report and write it to ``out`` atomically; return the context."""
    ctx = build_report(paths, dataset, scenes, title, unit)
    write_page(out, render("report.html", **{k: v for k, v in ctx.items()
                                            if k not in ("summary", "cofe_data", "tables",
                                                         "comparison_data",
                                                         "history_effect_data")}))
    return ctx
