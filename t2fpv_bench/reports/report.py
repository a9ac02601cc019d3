"""The HTML report of one run, several, or a grid's: one self-contained file.

:func:`collect_runs` finds the run records (a run directory, or a directory of run
directories); :func:`build_report` turns them into tables and figures; :func:`write_report`
renders ``report.html``.  Runs of one method (same plugins, configuration, options, profile)
over several seeds are pooled: mean ± standard deviation over seeds.

Sections: the paper's Table III layout; the CoFE effect as a paired difference over the same
test agents with a bootstrap 95 % interval; ego against detections; results by missing-history
slice; the history error before and after correction; medians and the miss rate at 2 m; the
dataset card beside the paper's Tables II and IV; provenance; figures (minADE per fold per
method, trajectories of chosen test scenes).  Everything per agent (miss rate, the bootstrap,
trajectories) needs the dataset (``dataset``) and the runs' predictions files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench import __version__
from t2fpv_bench.errors import BenchError, SubmissionError
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.reports import figures
from t2fpv_bench.reports.agents import MISS_DISTANCE, AgentErrors, bootstrap_mean, fold_errors
from t2fpv_bench.reports.html import HtmlTable, render, write_page
from t2fpv_bench.reports.paper import DISPLAY, PAPER_TABLE_II, PAPER_TABLE_III, paper_cell
from t2fpv_bench.reports.submissions import method_key, plugin_label
from t2fpv_bench.runs.record import RunRecord, read_record
from t2fpv_bench.tables import Table

#: Most methods drawn side by side in one trajectory figure.
MAX_PANELS = 6
#: Layout of the optional ``histories/<fold>.npz`` a run may write: the imputed history (before
#: the corrector) and the final one the predictor saw, [A, 8, 2] in the test split's row order.
HISTORY_ARRAYS = ("imputed", "final")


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

    @property
    def cofe(self) -> bool:
        return self.corrector is not None

    @property
    def label(self) -> str:
        parts = [self.imputer] + ([self.corrector] if self.corrector else []) + [self.predictor]
        return " + ".join(parts)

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


def table3_tables(methods: list[Method]) -> list[HtmlTable]:
    """Per predictor (and profile): rows imputer x CoFE, columns the five folds and the
    average as ``minADE / minFDE`` (± std over seeds); the better of with and without CoFE
    (lower minADE) in bold; the paper's average beside."""
    out = []
    keys = list(dict.fromkeys((m.predictor, m.profile) for m in methods))
    for pred, profile in keys:
        ms = [m for m in methods if m.predictor == pred and m.profile == profile]
        cols = ["imputer", "CoFE", "seeds", *FOLDS, "Avg", "paper Avg"]
        name = DISPLAY.get(pred, pred)
        t = Table(cols, title=f"{name} (profile {profile}): minADE / minFDE, metres")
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
            cell = paper_cell(m.runs[0].record["plugins"])
            opts = m.runs[0].record.get("plugin_options", {})
            faithful = cell is not None and not any(opts.get(k) for k in opts)
            paper = PAPER_TABLE_III[cell] if faithful else None
            t.add(DISPLAY.get(m.imputer, m.imputer), "yes" if m.cofe else "no",
                  ",".join(map(str, m.seeds)), *cells,
                  "-" if paper is None else f"{paper[0]:.2f} / {paper[1]:.2f}")
            ades.append(row_ade)
        bold = set()
        for i, m in enumerate(ms):
            twin = [j for j, o in enumerate(ms) if o.imputer == m.imputer and o.cofe != m.cofe]
            for c in range(len(FOLDS) + 1):
                mine = ades[i][c]
                if mine is None:
                    continue
                if all(ades[j][c] is None or mine <= ades[j][c] for j in twin) and twin:
                    bold.add((i, 3 + c))
        if any(len(m.common_folds) != len(FOLDS) for m in ms):
            t.notes.append("* average over the folds every seed finished, not all five")
        t.notes.append("bold: the better (lower minADE) of with and without CoFE; ± is the "
                       "standard deviation over seeds")
        out.append(HtmlTable(t, bold=bold, id=f"table3-{pred}-{profile}"))
    return out


def summary_table(methods: list[Method]) -> Table:
    """One row per method: averages and the paper's number (what ``report`` prints)."""
    t = Table(["method", "profile", "seeds", "folds", "minADE", "minFDE", "std ADE",
               "paper ADE", "paper FDE"], title="runs in the report (averages over folds)")
    for m in methods:
        a, d = method_average(m, _test("min_ade")), method_average(m, _test("min_fde"))
        cell = paper_cell(m.runs[0].record["plugins"])
        paper = PAPER_TABLE_III.get(cell) if cell else None
        t.add(m.label, m.profile, ",".join(map(str, m.seeds)), " ".join(m.common_folds),
              a[0], d[0], a[1], paper[0] if paper else None, paper[1] if paper else None)
    return t


def _avg_over_folds(m: Method, getter: Any) -> float | None:
    """Plain mean over the common folds of the mean over seeds."""
    vals = []
    for f in m.common_folds:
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


def history_table(methods: list[Method]) -> Table:
    """History error (mean distance to the GT history, metres) of the imputed history and of
    the final one (after the corrector), over all points and over the missing ones."""
    t = Table(["method", "profile", "imputed all", "imputed missing", "final all",
               "final missing", "change (missing)"],
              title="history error before and after correction (mean over seeds and folds)")
    for m in methods:
        vals = [_avg_over_folds(m, lambda fr, s=s, k=k: fr["history_error"][s].get(k))
                for s in ("imputed", "final") for k in ("all", "missing")]
        change = None if vals[1] is None or vals[3] is None else vals[3] - vals[1]
        t.add(m.label, m.profile, *vals, change)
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
    """Per-agent errors of (run, fold), computed once."""

    def __init__(self, dataset: Any):
        self.dataset = dataset
        self._cache: dict[tuple[str, str], AgentErrors] = {}

    def get(self, run: Run, fold: str) -> AgentErrors:
        key = (str(run.dir), fold)
        if key not in self._cache:
            split = self.dataset.split(fold, "test")
            self._cache[key] = fold_errors(run.dir, run.folds[fold], split)
        return self._cache[key]


def miss_rates(methods: list[Method], agents: AgentCache) -> dict[str, float | None]:
    """Miss rate per method: mean over seeds, then over the common folds."""
    out = {}
    for m in methods:
        per_fold = [float(np.mean([agents.get(r, f).miss_rate() for r in m.runs]))
                    for f in m.common_folds]
        out[m.key] = float(np.mean(per_fold)) if per_fold else None
    return out


def cofe_pairs(methods: list[Method]) -> list[tuple[Method, Method]]:
    """(without, with) CoFE pairs: same predictor, imputer and profile."""
    pairs = []
    for m in methods:
        if m.cofe:
            continue
        for o in methods:
            if o.cofe and (o.predictor, o.imputer, o.profile) == (m.predictor, m.imputer,
                                                                  m.profile):
                pairs.append((m, o))
    return pairs


def cofe_effect(pairs: list[tuple[Method, Method]], agents: AgentCache | None
                ) -> tuple[Table, list[dict[str, Any]]]:
    """The CoFE effect per combination: minADE with CoFE minus without, paired over the same
    test agents and the same seeds, with a scene bootstrap 95 % interval (needs ``agents``)."""
    t = Table(["predictor", "imputer", "profile", "seeds paired", *FOLDS, "Avg"],
              title="CoFE effect: minADE with minus without CoFE (m), mean [95 % interval]")
    data = []
    for without, with_ in pairs:
        seeds = sorted(set(without.seeds) & set(with_.seeds))
        cells: list[Any] = []
        diffs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for f in FOLDS:
            runs = [(next(r for r in without.runs if r.seed == s),
                     next(r for r in with_.runs if r.seed == s)) for s in seeds]
            runs = [(a, b) for a, b in runs if f in a.folds and f in b.folds]
            if not runs:
                continue
            if agents is None:
                diffs[f] = (np.array([b.folds[f]["test"]["min_ade"] - a.folds[f]["test"][
                    "min_ade"] for a, b in runs]), np.array([]))
                continue
            d = np.mean([agents.get(b, f).ade - agents.get(a, f).ade for a, b in runs],
                        axis=0)
            diffs[f] = (d, agents.get(runs[0][0], f).scene)
        if agents is not None and diffs:
            boot = bootstrap_mean(diffs)
            for f in FOLDS:
                b = boot["folds"].get(f)
                cells.append("-" if b is None else
                             f"{b['mean']:+.3f} [{b['lo']:+.3f}, {b['hi']:+.3f}]")
            avg = boot["average"]
            cells.append("-" if avg is None else
                         f"{avg['mean']:+.3f} [{avg['lo']:+.3f}, {avg['hi']:+.3f}]")
            data.append({"predictor": without.predictor, "imputer": without.imputer,
                         "seeds": seeds, **boot})
        else:
            means = {f: float(np.mean(v[0])) for f, v in diffs.items()}
            cells += [f"{means[f]:+.3f}" if f in means else "-" for f in FOLDS]
            cells.append(f"{np.mean(list(means.values())):+.3f}" if len(means) > 1 else "-")
        t.add(DISPLAY.get(without.predictor, without.predictor),
              DISPLAY.get(without.imputer, without.imputer), without.profile,
              ",".join(map(str, seeds)) or "-", *cells)
    if agents is None:
        t.notes.append("differences of the recorded means only; the paired bootstrap needs "
                       "--dataset")
    else:
        t.notes.append("negative: CoFE lowers the error. Per-agent differences averaged over "
                       "the paired seeds; the interval resamples test scenes (1,000 draws); "
                       "Avg resamples every fold and averages the fold means")
    return t, data


def card_tables(dataset: Any) -> list[Table]:
    """The dataset card: test-split statistics beside the paper's Table IV, detection and
    tracking quality beside Table II (blank for datasets built before Table II was measured)."""
    from t2fpv_bench.dataset.card import PAPER_TABLE_IV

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


def read_histories(run: Run, fold: str, num_agents: int) -> dict[str, np.ndarray] | None:
    """The run's recorded histories of ``fold`` (``histories/<fold>.npz``, arrays
    :data:`HISTORY_ARRAYS`), or None when it recorded none."""
    from t2fpv_bench.dataset.npzio import NpzError, read_npz

    path = run.dir / "histories" / f"{fold}.npz"
    if not path.is_file():
        return None
    try:
        arrays = read_npz(path, max_bytes=64 * num_agents * 8 * 2 * 2 + (1 << 20),
                          names=list(HISTORY_ARRAYS))
    except (NpzError, OSError, ValueError, KeyError) as exc:
        raise SubmissionError(f"{path}: unreadable histories file: {exc}") from None
    for k in HISTORY_ARRAYS:
        if arrays[k].shape != (num_agents, 8, 2):
            raise SubmissionError(f"{path}: {k!r} has shape {arrays[k].shape}, expected "
                                  f"({num_agents}, 8, 2)")
    return arrays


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


def build_report(paths: list[str | Path], dataset: Any = None,
                 scenes: list[str] | None = None, title: str | None = None) -> dict[str, Any]:
    """Everything the report shows, as template context (tables, SVG figures, notes)."""
    runs = collect_runs(paths)
    methods = group_methods(runs)
    run_hash = runs[0].record["dataset"]["content_hash"]
    if dataset is not None and dataset.content_hash != run_hash:
        raise ReportError(f"the runs were scored on dataset {run_hash[:12]}, but {dataset.root} "
                          f"is {dataset.content_hash[:12]}")
    agents = AgentCache(dataset) if dataset is not None else None
    miss = miss_rates(methods, agents) if agents is not None else {}
    cofe_t, cofe_data = cofe_effect(cofe_pairs(methods), agents)
    present = [f for f in FOLDS if any(f in m.common_folds for m in methods)]
    bars = [(f"{m.label} ({m.profile})" if len({x.profile for x in methods}) > 1 else m.label,
             {f: _stat(m.fold_values(f, _test("min_ade"))) for f in m.common_folds})
            for m in methods]
    figs = [{"id": "fig-ade", "svg": figures.ade_per_fold(bars, present),
             "caption": "minADE per fold per method (error bars: std over seeds)"}]
    warnings: list[str] = []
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
                f"test scene {fold}:{index}: raw detections (x; o the ego), imputed history "
                "(dotted), corrected history (solid, CoFE runs), GT history and future (black, "
                "dashed future) and the K = 20 predictions. " + " ".join(notes)).strip()})
    else:
        warnings.append("no --dataset: the miss rate, the CoFE bootstrap, the trajectory "
                        "figures and the dataset card need it")
    profiles = sorted({m.profile for m in methods})
    ctx: dict[str, Any] = {
        "title": title or f"t2fpv-bench report: {len(runs)} run{'s' * (len(runs) != 1)}",
        "version": __version__,
        "subtitle": f"dataset {run_hash[:12]} ({runs[0].record['dataset']['source']}), "
                    f"profile {', '.join(profiles)}, {len(methods)} methods, seeds "
                    f"{','.join(map(str, sorted({r.seed for r in runs})))}",
        "warnings": warnings,
        "table3": [t.context() for t in table3_tables(methods)],
        "cofe": HtmlTable(cofe_t, id="cofe").context() if cofe_t.rows else None,
        "ego": HtmlTable(ego_table(methods), id="ego").context(),
        "slices": HtmlTable(slices_table(methods), id="slices").context(),
        "history": HtmlTable(history_table(methods), id="history").context(),
        "errors": HtmlTable(errors_table(methods, miss), id="errors").context(),
        "provenance": HtmlTable(provenance_table(runs), id="provenance").context(),
        "card": None,
        "figures": figs,
        "summary": summary_table(methods),
        "cofe_data": cofe_data,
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
                 scenes: list[str] | None = None, title: str | None = None) -> dict[str, Any]:
    """Build the report and write it to ``out`` atomically; return the context."""
    ctx = build_report(paths, dataset, scenes, title)
    write_page(out, render("report.html", **{k: v for k, v in ctx.items()
                                            if k not in ("summary", "cofe_data")}))
    return ctx
