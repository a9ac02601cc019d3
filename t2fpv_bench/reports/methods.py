"""The runs of a report and the methods they pool: runs of one method (same plugins,
configuration, options, training settings, profile) over several seeds give mean ± sample
standard deviation; methods of one name that differ in their settings say how in their label."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.errors import BenchError
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports.identity import (
    differing_settings,
    method_key,
    method_settings,
    plugin_label,
)
from t2fpv_bench.runs.record import RunRecord, read_record


class ReportError(BenchError):
    """The runs given to the report cannot be reported together."""


@dataclass
class Run:
    """A run record and where it lives."""

    dir: Path
    record: dict[str, Any]

    @property
    def seed(self) -> int:
        return int(self.record["seed"])

    @property
    def folds(self) -> dict[str, dict[str, Any]]:
        return self.record["folds"]


@dataclass
class Method:
    """Runs of one method (everything but the seed)."""

    key: str
    predictor: str
    imputer: str
    corrector: str | None
    profile: str
    runs: list[Run] = field(default_factory=list)
    variant: str = ""

    @property
    def cofe(self) -> bool:
        return self.corrector is not None

    @property
    def label(self) -> str:
        """``imputer + [corrector +] predictor``, with what sets it apart from a method of the
        same plugins (``(training.lr=0.01)``) when there is one."""
        parts = [self.imputer] + ([self.corrector] if self.corrector else []) + [self.predictor]
        return " + ".join(parts) + (f" ({self.variant})" if self.variant else "")

    @property
    def seeds(self) -> list[int]:
        return sorted(r.seed for r in self.runs)

    def fold_values(self, fold: str, getter: Any) -> list[float]:
        """``getter(fold_record)`` over the seeds that finished ``fold`` (None dropped)."""
        vals = [getter(r.folds[fold]) for r in self.runs if fold in r.folds]
        return [float(v) for v in vals if v is not None]

    @property
    def common_folds(self) -> list[str]:
        """Folds every seed finished."""
        return [f for f in FOLDS if all(f in r.folds for r in self.runs)]


def collect_runs(paths: list[str | Path]) -> list[Run]:
    """Run records under ``paths``: a run directory (``result.json``) or a directory whose
    subdirectories are runs (a grid).  Records are validated; runs without a finished fold
    are left out."""
    runs: list[Run] = []
    for p in map(Path, paths):
        if (p / "result.json").is_file():
            found = [p]
        elif p.is_file() and p.name == "result.json":
            found = [p.parent]
        elif p.is_dir():
            found = sorted(d for d in p.iterdir() if (d / "result.json").is_file())
        else:
            raise ReportError(f"{p}: not found")
        if not found:
            raise ReportError(f"{p}: holds no run (no result.json in it or in its "
                              "subdirectories)")
        for d in found:
            rec: RunRecord = read_record(d / "result.json")
            if rec.folds:
                runs.append(Run(d, rec.to_dict()))
    if not runs:
        raise ReportError("no run with a finished fold among " + ", ".join(map(str, paths)))
    hashes = sorted({r.record["dataset"]["content_hash"] for r in runs})
    if len(hashes) > 1:
        raise ReportError("the runs were scored on different datasets "
                          f"({', '.join(h[:12] for h in hashes)}); report them separately")
    return runs


def paired_seeds(a: Method, b: Method) -> list[int]:
    """The seeds both methods ran, sorted."""
    return sorted(set(a.seeds) & set(b.seeds))


def paired_runs(a: Method, b: Method, fold: str) -> list[tuple[Run, Run]]:
    """``(run of a, run of b)`` per paired seed (:func:`paired_seeds`) where both finished
    ``fold``."""
    runs = [(next(r for r in a.runs if r.seed == s), next(r for r in b.runs if r.seed == s))
            for s in paired_seeds(a, b)]
    return [(x, y) for x, y in runs if fold in x.folds and fold in y.folds]


def group_methods(runs: list[Run]) -> list[Method]:
    """Pool runs into methods (ordered by predictor, imputer, CoFE, profile); a seed given twice
    for one method is an error."""
    methods: dict[str, Method] = {}
    for run in runs:
        rec = run.record
        opts = rec.get("plugin_options", {})
        p = rec["plugins"]
        key = method_key(rec)
        m = methods.setdefault(key, Method(
            key, plugin_label(p["predictor"], opts.get("predictor")),
            plugin_label(p["imputer"], opts.get("imputer")),
            None if p["corrector"] is None else plugin_label(p["corrector"],
                                                             opts.get("corrector")),
            str(rec["profile"]["name"])))
        if run.seed in m.seeds:
            other = next(r for r in m.runs if r.seed == run.seed)
            raise ReportError(f"{other.dir} and {run.dir} are the same method and seed "
                              f"({m.label}, seed {run.seed}); give one")
        m.runs.append(run)
    by_label: dict[str, list[Method]] = {}
    for m in methods.values():
        by_label.setdefault(m.label, []).append(m)
    for same in by_label.values():
        if len(same) > 1:
            settings = [method_settings(m.runs[0].record) for m in same]
            keys = differing_settings(settings)
            for m, st in zip(same, settings, strict=True):
                m.variant = ", ".join(f"{k}={st.get(k, '-')}" for k in keys)
    order = {"vrnn": 0, "avrnn": 1, "sgnet": 2, "linear": 0, "smooth": 1, "naomi": 2}
    return sorted(methods.values(), key=lambda m: (
        order.get(m.predictor, 9), m.predictor, order.get(m.imputer, 9), m.imputer, m.cofe,
        m.profile))


def _stat(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    return float(np.mean(values)), (float(np.std(values, ddof=1)) if len(values) > 1 else None)


def _pm(mean: float | None, std: float | None, digits: int = 3) -> str:
    if mean is None:
        return "-"
    return f"{mean:.{digits}f}" + (f"±{std:.{digits}f}" if std is not None else "")


def _test(key: str) -> Any:
    return lambda fr: fr["test"].get(key)


def method_average(m: Method, getter: Any) -> tuple[float | None, float | None]:
    """Mean ± std over seeds of the plain mean over the method's common folds."""
    folds = m.common_folds
    if not folds:
        return None, None
    per_seed = []
    for r in m.runs:
        vals = [getter(r.folds[f]) for f in folds]
        if any(v is None for v in vals):
            return None, None
        per_seed.append(float(np.mean(vals)))
    return _stat(per_seed)
