"""The effect of a corrector on the prediction: every two methods that share predictor,
imputer and profile and differ in the corrector are paired (each corrector against none, two
correctors against each other), and the change in minADE is taken per test agent over the paired
seeds, with a clustered bootstrap interval (:func:`~t2fpv_bench.reports.agents.bootstrap_mean`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.agents import (
    BOOTSTRAP_SAMPLES,
    DEFAULT_CLUSTER,
    bootstrap_mean,
    level_label,
)
from t2fpv_bench.reports.methods import Method, paired_runs, paired_seeds
from t2fpv_bench.reports.paper import DISPLAY, corrector_name
from t2fpv_bench.reports.sections import UNIT_TEXT, AgentCache
from t2fpv_bench.tables import Table


def _corrector_order(corrector: str | None) -> tuple[int, str]:
    """None first, then CoFE's variants, then the other correctors by name."""
    if corrector is None:
        return (0, "")
    return (1 if corrector.startswith("cofe") else 2, corrector)


def cofe_pairs(methods: list[Method]) -> list[tuple[Method, Method]]:
    """(against, with) pairs of methods that share predictor, imputer and profile and differ in
    the corrector: every corrector against none, and every two correctors against each other
    (none first, then CoFE's variants, then the others by name: ``with`` is the later one)."""
    pairs = []
    for m in methods:
        for o in methods:
            if (o.predictor, o.imputer, o.profile) == (m.predictor, m.imputer, m.profile) and \
                    _corrector_order(m.corrector) < _corrector_order(o.corrector):
                pairs.append((m, o))
    return sorted(pairs, key=lambda p: p[0].corrector is not None)  # against none first


def interval_text(b: dict[str, Any] | None) -> str:
    """``+0.012 [-0.003, +0.027]``: a bootstrap result's mean and interval (``-`` for None)."""
    return "-" if b is None else f"{b['mean']:+.3f} [{b['lo']:+.3f}, {b['hi']:+.3f}]"


def cofe_effect(pairs: list[tuple[Method, Method]], agents: AgentCache | None,
                unit: str = DEFAULT_CLUSTER) -> tuple[Table, list[dict[str, Any]]]:
    """A corrector's effect per combination: minADE of ``with`` minus ``against`` (no corrector
    or another one, :func:`cofe_pairs`), paired over the same test agents and the same seeds,
    with a bootstrap interval (coverage :data:`~t2fpv_bench.reports.agents.LEVEL`) that
    resamples clusters of test rows (``unit``, one of
    :data:`~t2fpv_bench.reports.agents.CLUSTERS`) and the paired seeds (needs
    ``agents``).  Each item of the data names the pair: ``predictor``, ``imputer``,
    ``corrector`` (the label of the one with), ``against`` (the other one's corrector label, None
    for none), ``profile``, the methods' keys ``without`` and ``with``, and the paired
    ``seeds``."""
    t = Table(["predictor", "imputer", "profile", "with", "against", "seeds paired", *FOLDS,
               "Avg"],
              title="Corrector effect: minADE of 'with' minus 'against' (m), mean "
              f"[{level_label()} interval]")
    t.align = ["l", "l", "l", "l", "l", "l", *["r"] * (len(FOLDS) + 1)]
    data = []
    for without, with_ in pairs:
        seeds = paired_seeds(without, with_)
        cells: list[Any] = []
        diffs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for f in FOLDS:
            runs = paired_runs(without, with_, f)
            if not runs:
                continue
            if agents is None:
                diffs[f] = (np.array([b.folds[f]["test"]["min_ade"] - a.folds[f]["test"][
                    "min_ade"] for a, b in runs]), np.array([]))
                continue
            d = np.stack([agents.get(b, f).ade - agents.get(a, f).ade for a, b in runs])
            diffs[f] = (d, agents.get(runs[0][0], f).clusters(unit))
        if agents is not None and diffs:
            boot = bootstrap_mean(diffs, unit=unit)
            cells += [interval_text(boot["folds"].get(f)) for f in FOLDS]
            cells.append(interval_text(boot["average"]))
            data.append({"predictor": without.predictor, "imputer": without.imputer,
                         "corrector": with_.corrector, "against": without.corrector,
                         "profile": without.profile,
                         "without": without.key, "with": with_.key, "seeds": seeds, **boot})
        else:
            means = {f: float(np.mean(v[0])) for f, v in diffs.items()}
            cells += [f"{means[f]:+.3f}" if f in means else "-" for f in FOLDS]
            cells.append(f"{np.mean(list(means.values())):+.3f}" if len(means) > 1 else "-")
        t.add(DISPLAY.get(without.predictor, without.predictor),
              DISPLAY.get(without.imputer, without.imputer), without.profile,
              corrector_name(with_.corrector), corrector_name(without.corrector),
              ",".join(map(str, seeds)) or "-", *cells)
    if agents is None:
        t.notes.append("differences of the recorded means only; the paired bootstrap needs "
                       "--dataset")
    else:
        t.notes.append(
            "negative: 'with' lowers the error against 'against'. Mean of the per-agent "
            "differences over the paired "
            f"seeds; the interval resamples {UNIT_TEXT[unit]} and, with several seeds, the "
            f"seeds ({BOOTSTRAP_SAMPLES:,} draws); Avg resamples every fold and averages the "
            "fold means")
    return t, data
