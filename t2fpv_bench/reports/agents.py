"""Per-agent errors of a run's fold, read back from its predictions file, and the paired
bootstrap of a difference between two methods over the same test agents.

The predictions file is read with ``allow_pickle=False`` (:func:`t2fpv_bench.predictions.
read_predictions`), checked against the sha256 the record holds, matched to the dataset's test
split by stable agent id, and scored with the harness's own minimum over K.

Rows of a test split are not independent: the rows of one scene share its ego and window,
windows start every frame step and overlap by 95 %, and one pedestrian appears in many windows
and in many egos' views.  The bootstrap therefore resamples *clusters* of rows, by default
blocks of consecutive time (:data:`CLUSTERS`; docs/evaluation.md, "Intervals", has the measured
widths of each choice).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.constants import SEQ_LEN
from t2fpv_bench.errors import SubmissionError
from t2fpv_bench.metrics import min_ade_fde
from t2fpv_bench.raw import sha256_file

#: Distance (metres) beyond which a final point is a miss.
MISS_DISTANCE = 2.0
#: Bootstrap resamples and the seed of their generator.
BOOTSTRAP_SAMPLES = 1000
BOOTSTRAP_SEED = 0
#: Coverage of the bootstrap intervals the harness prints.
LEVEL = 0.95
#: Resampling units: ``block`` (rows whose window starts in the same 8 s of one raw file),
#: ``pedestrian`` (rows of one agent identity of one raw file), ``scene`` (rows of one scene).
CLUSTERS = ("block", "pedestrian", "scene")
#: The unit the harness's intervals resample.
DEFAULT_CLUSTER = "block"
#: Length of a time block in frame steps: one window (8 observed + 12 predicted, 8 s).
BLOCK_STEPS = SEQ_LEN


@dataclass(frozen=True)
class AgentErrors:
    """Per-agent minADE / minFDE [A] of one fold's test split, in the split's row order, with
    the cluster of every row [A] for each unit of :data:`CLUSTERS` (dense ids from 0)."""

    fold: str
    ade: np.ndarray
    fde: np.ndarray
    scene: np.ndarray
    block: np.ndarray
    pedestrian: np.ndarray

    def miss_rate(self, distance: float = MISS_DISTANCE) -> float | None:
        """Share of agents whose minFDE exceeds ``distance`` metres."""
        return float((self.fde > distance).mean()) if self.fde.size else None

    def clusters(self, unit: str = DEFAULT_CLUSTER) -> np.ndarray:
        """The cluster id of every row [A] for ``unit`` (one of :data:`CLUSTERS`)."""
        if unit not in CLUSTERS:
            raise ValueError(f"unknown resampling unit {unit!r}: expected one of "
                             f"{', '.join(CLUSTERS)}")
        return getattr(self, unit)


def scene_of_rows(scene_start: np.ndarray) -> np.ndarray:
    """The scene index of every row [A] from ``scene_start`` [S+1]."""
    start = np.asarray(scene_start, dtype=np.int64)
    return np.repeat(np.arange(len(start) - 1), np.diff(start))


def _dense(*columns: np.ndarray) -> np.ndarray:
    """Dense ids (0, 1, ... in sorted order of the tuples) of the rows' ``columns`` tuples."""
    if not columns[0].size:
        return np.zeros(0, dtype=np.int64)
    _, inv = np.unique(np.stack([np.asarray(c, dtype=np.int64) for c in columns], axis=1),
                       axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def time_blocks(file_index: np.ndarray, window_start: np.ndarray,
                steps: int = BLOCK_STEPS) -> np.ndarray:
    """Dense block id of every row [A]: rows of one raw file whose windows start within the same
    ``steps`` frame steps (counted from the file's first window start).  A file's frame step is
    the smallest gap between its window starts (windows start at every frame step)."""
    file_index = np.asarray(file_index, dtype=np.int64)
    window_start = np.asarray(window_start, dtype=np.int64)
    block = np.zeros_like(window_start)
    for f in np.unique(file_index):
        sel = file_index == f
        starts = np.unique(window_start[sel])
        gaps = np.diff(starts)
        step = int(gaps.min()) if gaps.size else 1
        block[sel] = (window_start[sel] - starts[0]) // (steps * step)
    return _dense(file_index, block)


def row_clusters(split: Any) -> dict[str, np.ndarray]:
    """The cluster ids [A] of a split's rows for every unit of :data:`CLUSTERS`."""
    a = split.arrays
    return {"scene": scene_of_rows(a["scene_start"]),
            "block": time_blocks(a["file_index"], a["window_start"]),
            "pedestrian": _dense(a["file_index"], a["agent_id"])}


def load_predictions(run_dir: Path, fold_record: dict[str, Any], split: Any) -> tuple[
        np.ndarray, np.ndarray]:
    """The fold's predictions [A, K, 12, 2] and, for every prediction row, its split row [A];
    the file must be the one the record names (sha256)."""
    from t2fpv_bench.predictions import match_agents, read_predictions, size_bound

    path = Path(run_dir) / fold_record["predictions"]
    if not path.is_file():
        raise SubmissionError(f"{path}: predictions file of fold {fold_record['fold']} "
                              "not found (the record lists it)")
    digest = sha256_file(path)
    if digest != fold_record["predictions_sha256"]:
        want = fold_record["predictions_sha256"][:12]
        raise SubmissionError(f"{path}: sha256 {digest[:12]}... differs from the record's "
                              f"{want}... (the file changed since the run)")
    preds = read_predictions(path, max_bytes=size_bound(split.num_agents))
    rows = match_agents(preds.keys, split.agent_keys(), where=str(path))
    return preds.pred, rows


def fold_errors(run_dir: Path, fold_record: dict[str, Any], split: Any) -> AgentErrors:
    """Per-agent errors of one fold of a run (``fold_record``: the record's fold dict), in the
    split's row order whatever the order of the predictions file."""
    pred, rows = load_predictions(run_dir, fold_record, split)
    gt = np.asarray(split.arrays["gt_fut"])
    ade_p, fde_p = min_ade_fde(pred, gt[rows])
    ade = np.empty(gt.shape[0])
    fde = np.empty(gt.shape[0])
    ade[rows] = ade_p
    fde[rows] = fde_p
    return AgentErrors(fold_record["fold"], ade, fde, **row_clusters(split))


#: Layout of the optional ``histories/<fold>.npz`` a run may write: the imputed history (before
#: the corrector) and the final one the predictor saw, [A, 8, 2] in the test split's row order.
HISTORY_ARRAYS = ("imputed", "final")


def read_histories(run: Any, fold: str, num_agents: int) -> dict[str, np.ndarray] | None:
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


def cluster_sums(values: np.ndarray, cluster: np.ndarray) -> np.ndarray:
    """Per-cluster sums [Q, C] of ``values`` [Q, A] (Q quantities over A rows) by
    ``cluster`` [A]: any integer ids, made dense in sorted order (C distinct ids; dense ids
    from 0 keep their order)."""
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    cluster = np.asarray(cluster, dtype=np.int64)
    if cluster.shape != values.shape[1:]:
        raise ValueError(f"{values.shape[1]} rows but {cluster.size} clusters")
    ids, dense = np.unique(cluster, return_inverse=True)
    return np.stack([np.bincount(dense.reshape(-1), weights=row, minlength=ids.size)
                     for row in values])


def cluster_draws(rng: np.random.Generator, n_clusters: int, samples: int = BOOTSTRAP_SAMPLES,
                  chunk: int = 50) -> Iterator[tuple[slice, np.ndarray]]:
    """The bootstrap's draws of clusters with replacement, ``chunk`` draws at a time: for each
    chunk, the slice of the draws it holds and the drawn cluster ids [n, n_clusters]."""
    for lo in range(0, samples, chunk):
        hi = min(lo + chunk, samples)
        yield slice(lo, hi), rng.integers(0, n_clusters, size=(hi - lo, n_clusters))


def resampled_sums(sums: np.ndarray, rng: np.random.Generator,
                   samples: int = BOOTSTRAP_SAMPLES, chunk: int = 50) -> np.ndarray:
    """[samples, Q]: for every bootstrap draw of the C clusters with replacement
    (:func:`cluster_draws`), the sums of each quantity over the drawn clusters, from the
    per-cluster sums ``sums`` [Q, C] (:func:`cluster_sums`).  Every quantity sees the same
    draws, so differences and ratios of them stay paired."""
    sums = np.asarray(sums, dtype=np.float64)
    out = np.empty((samples, sums.shape[0]))
    for part, idx in cluster_draws(rng, sums.shape[1], samples, chunk):
        for q, row in enumerate(sums):  # one [n, C] gather at a time: bounded memory
            out[part, q] = row[idx].sum(axis=1)
    return out


def percentile_interval(draws: np.ndarray, level: float = LEVEL) -> tuple[float, float] | None:
    """The percentile interval of coverage ``level`` of bootstrap ``draws`` [N] (NaN draws,
    statistics undefined on a draw, left out); None when every draw is NaN."""
    draws = np.asarray(draws, dtype=np.float64)
    draws = draws[~np.isnan(draws)]
    if not draws.size:
        return None
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(draws, [tail, 100 - tail])
    return float(lo), float(hi)


def check_level(level: float) -> None:
    """Refuse an interval level outside (0, 1)."""
    if not 0 < level < 1:
        raise ValueError(f"interval level {level} must lie in (0, 1)")


def bootstrap_mean(diffs: dict[str, tuple[np.ndarray, np.ndarray]],
                   samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED,
                   level: float = LEVEL, unit: str = DEFAULT_CLUSTER,
                   chunk: int = 50) -> dict[str, Any]:
    """Mean of paired per-agent differences with a percentile bootstrap interval of coverage
    ``level``.

    ``diffs`` maps a fold to ``(d, cluster [A])``: ``d`` is [A] (one pair of runs) or [S, A]
    (one row per paired training seed), ``cluster`` the resampling cluster of every row
    (``unit`` names it in the output).  Each resample draws the fold's clusters with
    replacement and, when there are several seeds, the seeds with replacement too (so the
    interval carries the spread over training seeds as well as over test agents), and takes the
    mean over the drawn rows and seeds.  The average's interval resamples every fold
    independently and takes the plain mean of the fold means (the fold average of Table III).
    Returns ``{"folds": {fold: {mean, lo, hi, agents, clusters, seeds}}, "average": {mean, lo,
    hi} | None, "samples", "level", "unit"}``.
    """
    check_level(level)
    rng = np.random.default_rng(seed)
    boots: dict[str, np.ndarray] = {}
    out: dict[str, Any] = {"folds": {}, "average": None, "samples": samples, "level": level,
                           "unit": unit}
    for fold, (d, cluster) in diffs.items():
        d = np.atleast_2d(np.asarray(d, dtype=np.float64))
        n_seeds, n_rows = d.shape
        if np.shape(cluster) != (n_rows,):
            raise ValueError(f"fold {fold}: {n_rows} differences but {np.size(cluster)} "
                             "clusters")
        per = cluster_sums(np.vstack([d, np.ones(n_rows)]), cluster)
        sums, counts = per[:-1], per[-1]
        n_cl = counts.size
        b = np.empty(samples)
        for part, idx in cluster_draws(rng, n_cl, samples, chunk):
            n = idx.shape[0]
            if n_seeds > 1:
                pick = rng.integers(0, n_seeds, size=(n, n_seeds))
                per_cluster = sums[pick].sum(axis=1)  # [n, C]: summed over the drawn seeds
            else:
                per_cluster = np.broadcast_to(sums[0], (n, n_cl))
            b[part] = np.take_along_axis(per_cluster, idx, axis=1).sum(axis=1) / (
                n_seeds * counts[idx].sum(axis=1))
        boots[fold] = b
        lo, hi = percentile_interval(b, level) or (math.nan, math.nan)
        out["folds"][fold] = {"mean": float(d.mean()), "lo": lo, "hi": hi,
                              "agents": int(n_rows), "clusters": n_cl, "seeds": int(n_seeds)}
    if len(boots) > 1:
        lo, hi = percentile_interval(np.mean(np.stack(list(boots.values())), axis=0),
                                     level) or (math.nan, math.nan)
        out["average"] = {"mean": float(np.mean([v["mean"] for v in out["folds"].values()])),
                          "lo": lo, "hi": hi}
    return out


def level_label(level: float = LEVEL) -> str:
    """``level`` as the tables print it, e.g. ``95 %``."""
    return f"{100 * level:g} %"
