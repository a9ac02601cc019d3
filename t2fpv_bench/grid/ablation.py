"""The ablation ladder scored: where the FPV error of a trajectory predictor comes from.

:func:`ablate` builds one frozen dataset per rung of the ladder
(:data:`~t2fpv_bench.dataset.ladder.LADDER`: ``bev``, ``fov``, ``occlusion``, ``detector``,
``sim``, each adding one perception error to the rung before; see
:mod:`t2fpv_bench.dataset.ladder`) into ``out/<rung>/`` — reusing a rung dataset already there
when it was built from the same raw data with the same seed and parameters — then runs one
non-learned imputer + predictor (default ``linear`` + ``cv``) on every chosen fold's test split
of every rung and writes the table as ``ablation.json``, ``ablation.md`` and a figure
``ablation.png``.

Per rung and fold the table holds the dataset card of the split (detection rows, dets per ego,
FPV error rate, det history ADE of the linear fill), the minADE/minFDE (K = 20) over all agents,
the detections' minADE, and the detections' minADE on the *common* rows: the detection rows
(same raw file, window, ego and agent) present in every rung scored, so that its steps measure
the errors alone, not the change of which pedestrians a rung keeps.  Each metric also has its
increment over the previous rung.  The ego rows are the same in every rung (the sampling noise
of their K futures may differ, the samples being drawn per chunk of agents).

The scores are those ``t2fpv-bench predict`` + ``evaluate`` give (the same plugins, seed and
chunks; :func:`t2fpv_bench.evaluation.instantiate`, :func:`t2fpv_bench.pipeline.run_inference`,
:mod:`t2fpv_bench.metrics`), computed in memory: no predictions file is written (the ``bev``
univ test split alone has about 720,000 agents, 1.4 GB of futures).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.card.tracking_eval import EVAL_WINDOWS
from t2fpv_bench.constants import K
from t2fpv_bench.dataset.format import LADDER, RUNG_ADDS
from t2fpv_bench.errors import BenchError, DatasetError, PluginError
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.tables import Table

#: Files :func:`ablate` writes into its output directory (besides the rung datasets).
RESULT_FILES = ("ablation.json", "ablation.md", "ablation.png")
#: Sampling seed of the predictions (as ``t2fpv-bench predict``'s default).
SAMPLE_SEED = 0
#: Scenes per inference chunk (as ``t2fpv-bench predict``'s default).
BATCH_SCENES = 256
#: Metrics with an increment over the previous rung.
STEPPED = ("min_ade", "min_fde", "det_min_ade", "common_det_min_ade", "det_hist_ade",
           "fpv_error_rate")


def _say(progress: bool, text: str) -> None:
    if progress:
        print(f"ablate: {text}", file=sys.stderr, flush=True)


def _reusable(ds: Any, rung: str, seed: int, values: dict[str, str],
              tracking_windows: int) -> str | None:
    """Why the dataset ``ds`` is not the rung's build with ``seed`` (and ``tracking_windows``)
    from the raw data with ``values``, or None when it is."""
    from t2fpv_bench.dataset.build import build_params
    from t2fpv_bench.dataset.format import BUILDER_VERSION
    from t2fpv_bench.jsonio import plain
    from t2fpv_bench.perception.params import PerceptionParams

    m = ds.manifest
    if m.get("source") != rung:
        return f"it is a {m.get('source')!r} dataset"
    if m.get("seed") != seed:
        return f"it was built with seed {m.get('seed')}, not {seed}"
    if m.get("builder_version") != BUILDER_VERSION:
        return f"it was built by builder {m.get('builder_version')}, not {BUILDER_VERSION}"
    # the Kalman noise estimates are derived from the raw data, parameters and seed checked here
    recorded = {k: v for k, v in plain(m.get("params") or {}).items() if k != "kalman_noise"}
    if recorded != plain(build_params(rung, PerceptionParams(), tracking_windows)):
        return "it was built with other parameters"
    if m.get("raw_values") != values:
        return "it was built from other raw data"
    return None


def ensure_rung(raw_dir: str | os.PathLike[str], out: str | os.PathLike[str], rung: str,
                seed: int = 0, workers: int = 1, progress: bool = True,
                values: dict[str, str] | None = None,
                tracking_windows: int = EVAL_WINDOWS) -> tuple[Any, bool]:
    """Return the opened dataset of ``rung`` in ``out/<rung>`` and whether it was reused: an
    existing one is verified and reused when built from the same raw data with the same seed
    and parameters (else :class:`~t2fpv_bench.errors.DatasetError`: nothing is replaced);
    otherwise it is built (default perception parameters; ``tracking_windows`` as
    :func:`~t2fpv_bench.dataset.build.build_dataset`'s, ``sim`` only).  ``values``: the raw
    data's :func:`~t2fpv_bench.perception.identity.raw_values` (read from ``raw_dir`` when
    None)."""
    from t2fpv_bench.dataset import Dataset
    from t2fpv_bench.dataset.build import build_dataset
    from t2fpv_bench.perception.identity import raw_values

    path = Path(out) / rung
    values = raw_values(raw_dir) if values is None else values
    if path.exists():
        ds = Dataset.open(path)
        why = _reusable(ds, rung, seed, values, tracking_windows)
        if why is not None:
            raise DatasetError(f"{path}: cannot reuse it for the {rung} rung: {why} (remove it "
                               "or choose another --out)")
        return ds, True
    build_dataset(raw_dir, path, source=rung, seed=seed, workers=workers, progress=progress,
                  tracking_windows=tracking_windows)
    return Dataset.open(path), False


def _plugins(imputer: str, predictor: str) -> tuple[Any, Any, dict[str, Any], dict[str, Any]]:
    """The two plugins, constructed with their defaults; a clear one-line error when one is
    not installed (``cv`` comes with the example plugin package)."""
    from t2fpv_bench.evaluation import instantiate
    from t2fpv_bench.registry import available

    for kind, name in (("imputer", imputer), ("predictor", predictor)):
        if ":" not in name and name not in available(kind):
            hint = (" (it comes with the example plugin package: pip install -e "
                    "plugins/t2fpv-example)" if (kind, name) == ("predictor", "cv") else "")
            raise PluginError(f"{kind} {name!r} is not installed{hint}; installed "
                              f"{kind}s: {', '.join(available(kind)) or '(none)'}")
    imp, imp_info = instantiate("imputer", imputer)
    pred, pred_info = instantiate("predictor", predictor)
    return imp, pred, imp_info, pred_info


def score_split(sd: Any, imputer: Any, predictor: Any, seed: int = SAMPLE_SEED,
                batch_scenes: int = BATCH_SCENES,
                progress: bool = False) -> tuple[dict[str, Any], np.ndarray]:
    """Predict every agent of a ``SplitData`` (K = 20; a progress bar on stderr with
    ``progress``) and score it; return the metrics of :func:`t2fpv_bench.metrics.summarize`
    and the per-agent minADE float64 [A]."""
    from t2fpv_bench.metrics import min_ade_fde, missing_fraction, summarize
    from t2fpv_bench.pipeline import run_inference

    a = sd.arrays
    pred = run_inference(sd, imputer, predictor, None, k=K, seed=seed, batch_scenes=batch_scenes,
                         progress=progress)
    ade, fde = min_ade_fde(pred, a["gt_fut"])
    del pred
    return summarize(ade, fde, a["is_ego"], missing_fraction(a["valid"])), ade


def _det_keys(sd: Any, names: dict[str, int]) -> np.ndarray:
    """int64 [D, 4]: (raw file index in ``names``, window start, ego id, agent id) of every
    detection row of a split."""
    a = sd.arrays
    det = ~np.asarray(a["is_ego"], dtype=bool)
    file_no = np.array([names[str(n)] for n in a["raw_files"]], dtype=np.int64)
    return np.stack([file_no[a["file_index"][det]], a["window_start"][det], a["ego_id"][det],
                     a["agent_id"][det]], axis=1).astype(np.int64)


def common_rows(keys: list[np.ndarray]) -> list[np.ndarray]:
    """Given the row keys int64 [N_i, 4] of each rung (unique within a rung), return per rung
    bool [N_i]: the row's key is present in every rung."""
    if not keys:
        return []
    allk = np.concatenate(keys)
    _, inv = np.unique(allk, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    count = np.bincount(inv, minlength=int(inv.max(initial=-1)) + 1)
    full = count[inv] == len(keys)
    bounds = np.cumsum([0] + [len(k) for k in keys])
    return [full[bounds[i]:bounds[i + 1]] for i in range(len(keys))]


def _mean(values: list[Any]) -> float | None:
    return None if not values or any(v is None for v in values) else float(np.mean(values))


def ablate(raw_dir: str | os.PathLike[str], out: str | os.PathLike[str],
           folds: list[str] | None = None, seed: int = 0, workers: int = 1,
           imputer: str = "linear", predictor: str = "cv", rungs: tuple[str, ...] = LADDER,
           progress: bool = True, tracking_windows: int = EVAL_WINDOWS) -> dict[str, Any]:
    """Build (or reuse) every rung's dataset in ``out``, score ``imputer`` + ``predictor`` on
    the test split of every fold in ``folds`` (default: all five) of every rung, write
    :data:`RESULT_FILES` into ``out`` and return the result (what ``ablation.json`` holds).

    Every rung's dataset holds all five folds (a build always does); ``folds`` only selects
    what is scored.  ``seed`` is the perception seed; predictions use :data:`SAMPLE_SEED`.
    ``tracking_windows``: windows per fold/split on which the ``sim`` build scores its tracker.
    """
    from t2fpv_bench.atomic import check_writable_dir
    from t2fpv_bench.perception.identity import raw_values

    folds = list(dict.fromkeys(folds)) if folds else list(FOLDS)
    bad = [f for f in folds if f not in FOLDS]
    if bad:
        raise BenchError(f"unknown fold {bad[0]!r}: expected folds among {', '.join(FOLDS)}")
    bad = [r for r in rungs if r not in LADDER]
    if bad or not rungs:
        raise BenchError(f"unknown rung {bad[0] if bad else '(none)'!r}: expected rungs among "
                         f"{', '.join(LADDER)}")
    if workers < 1:
        raise BenchError(f"--workers {workers}: expected a positive number")
    if tracking_windows < 0:
        raise BenchError(f"--tracking-windows {tracking_windows}: expected 0 or more")
    imp, pred, imp_info, pred_info = _plugins(imputer, predictor)
    out = check_writable_dir(out, "ablation directory")
    values = raw_values(raw_dir)

    datasets: dict[str, dict[str, Any]] = {}
    scores: dict[str, dict[str, dict[str, Any]]] = {}
    keys: dict[str, dict[str, np.ndarray]] = {}
    det_ade: dict[str, dict[str, np.ndarray]] = {}
    for i, rung in enumerate(rungs, 1):
        _say(progress, f"[{i}/{len(rungs)}] {rung}: {RUNG_ADDS[rung]}")
        ds, reused = ensure_rung(raw_dir, out, rung, seed, workers, progress, values,
                                 tracking_windows)
        _say(progress, f"[{i}/{len(rungs)}] {rung}: {'reused' if reused else 'built'} "
             f"{ds.root} ({ds.content_hash[:12]}); scoring {imputer} + {predictor}")
        # relative to the results directory, which holds the rungs (no machine-specific path)
        datasets[rung] = {"path": rung, "content_hash": ds.content_hash, "reused": reused}
        scores[rung], keys[rung], det_ade[rung] = {}, {}, {}
        for fold in folds:
            sd = ds.split(fold, "test")
            summary, ade = score_split(sd, imp, pred, progress=progress)
            card = ds.stats.get(fold, {}).get("test", {})
            scores[rung][fold] = {
                "num_ego": summary["num_ego"], "num_dets": summary["num_dets"],
                "dets_per_ego": card.get("dets_per_ego"),
                "det_hist_ade": card.get("det_hist_ade"),
                "fpv_error_rate": card.get("fpv_error_rate"),
                "min_ade": summary["min_ade"], "min_fde": summary["min_fde"],
                "ego_min_ade": summary["ego_min_ade"], "det_min_ade": summary["det_min_ade"],
                "det_min_fde": summary["det_min_fde"],
            }
            names = {str(n): j for j, n in enumerate(sorted(map(str, sd.arrays["raw_files"])))}
            keys[rung][fold] = _det_keys(sd, names)
            det_ade[rung][fold] = ade[~np.asarray(sd.arrays["is_ego"], dtype=bool)]
    for fold in folds:
        masks = common_rows([keys[r][fold] for r in rungs])
        for rung, mask in zip(rungs, masks, strict=True):
            s = scores[rung][fold]
            s["common_dets"] = int(mask.sum())
            s["common_det_min_ade"] = (float(det_ade[rung][fold][mask].mean()) if mask.any()
                                       else None)
    result = _result(rungs, folds, seed, imputer, predictor, imp_info, pred_info,
                     datasets, scores)
    write_results(result, out)
    return result


def _result(rungs: tuple[str, ...], folds: list[str], seed: int, imputer: str,
            predictor: str, imp_info: dict[str, Any], pred_info: dict[str, Any],
            datasets: dict[str, Any], scores: dict[str, dict[str, dict[str, Any]]]
            ) -> dict[str, Any]:
    """The result: per rung its dataset, per fold (and averaged over the folds) its metrics
    with ``step``: the increment of every :data:`STEPPED` metric over the previous rung."""
    groups = [*folds, "average"] if len(folds) > 1 else list(folds)
    for rung in rungs:
        if len(folds) > 1:
            per = scores[rung]
            avg: dict[str, Any] = {k: _mean([per[f][k] for f in folds])
                                   for k in per[folds[0]] if k not in ("num_ego", "num_dets",
                                                                       "common_dets")}
            for k in ("num_ego", "num_dets", "common_dets"):
                avg[k] = int(sum(per[f][k] for f in folds))
            per["average"] = avg
    for j, rung in enumerate(rungs):
        for g in groups:
            s = scores[rung][g]
            prev = scores[rungs[j - 1]][g] if j else None
            s["step"] = {k: (None if prev is None or s.get(k) is None or prev.get(k) is None
                             else float(s[k] - prev[k])) for k in STEPPED}
    return {
        "split": "test",
        "k": K,
        "seed": int(seed),
        "sample_seed": SAMPLE_SEED,
        "folds": folds,
        "imputer": imp_info,
        "predictor": pred_info,
        "rungs": [{"rung": r, "adds": RUNG_ADDS[r], "dataset": datasets[r],
                   "folds": {g: scores[r][g] for g in groups}} for r in rungs],
    }


def ablation_table(result: dict[str, Any]) -> Table:
    """The result as one table: per fold (and the average over folds) one row per rung."""
    cols = ["fold", "rung", "dets", "dets/ego", "fpv", "histADE", "minADE", "minFDE", "detADE",
            "d detADE", "common", "cmn detADE", "d cmn"]
    imp, pred = result["imputer"]["name"], result["predictor"]["name"]
    table = Table(cols, align=["l", "l"] + ["r"] * (len(cols) - 2),
                  title=f"ablation ladder: {imp} + {pred}, test splits, K={result['k']}, "
                  f"perception seed {result['seed']}")
    groups = list(result["rungs"][0]["folds"])
    for g in groups:
        for r in result["rungs"]:
            s = r["folds"][g]
            table.add(g, r["rung"], s["num_dets"], s["dets_per_ego"], s["fpv_error_rate"],
                      s["det_hist_ade"], s["min_ade"], s["min_fde"], s["det_min_ade"],
                      s["step"]["det_min_ade"], s["common_dets"], s["common_det_min_ade"],
                      s["step"]["common_det_min_ade"])
    table.notes += [
        "rungs: " + "; ".join(f"{r['rung']} adds {r['adds']}" for r in result["rungs"]),
        "fpv: share of missing detection history points; histADE: det history error (m) of "
        "the linear fill; minADE/minFDE: all agents (egos included); detADE: detection rows",
        "common: detection rows present in every rung (same file, window, ego, agent); "
        "cmn detADE their minADE; d: increment over the previous rung",
    ]
    return table


def ablation_figure(result: dict[str, Any]) -> bytes:
    """The figure of a result as PNG bytes: detection minADE on the common rows, and on each
    rung's own rows, per fold and rung."""
    from t2fpv_bench.reports.figures import ladder_figure, to_png

    rungs = [r["rung"] for r in result["rungs"]]
    groups = list(result["rungs"][0]["folds"])

    def values(key: str) -> dict[str, dict[str, float | None]]:
        return {r["rung"]: {g: r["folds"][g].get(key) for g in groups} for r in result["rungs"]}

    fig = ladder_figure(
        [("det minADE (m), rows in every rung", values("common_det_min_ade")),
         ("det minADE (m), each rung's rows", values("det_min_ade"))],
        rungs, groups,
        f"where FPV error comes from: {result['imputer']['name']} + "
        f"{result['predictor']['name']}, each rung adds one error")
    return to_png(fig)


def write_results(result: dict[str, Any], out: str | os.PathLike[str]) -> None:
    """Write :data:`RESULT_FILES` into ``out``, each atomically."""
    from t2fpv_bench.atomic import write_bytes_atomic
    from t2fpv_bench.jsonio import write_json_atomic

    out = Path(out)
    write_json_atomic(result, out / "ablation.json")
    text = ablation_table(result).markdown() + "\n"
    write_bytes_atomic(out / "ablation.md", text.encode("utf-8"))
    write_bytes_atomic(out / "ablation.png", ablation_figure(result))
