"""Per-agent errors of a run's fold, read back from its predictions file, and the paired
bootstrap of a difference between two methods over the same test agents.

The predictions file is read with ``allow_pickle=False`` (:func:`t2fpv_bench.predictions.
read_predictions`), checked against the sha256 the record holds, matched to the dataset's test
split by stable agent id, and scored with the harness's own minimum over K.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.errors import SubmissionError
from t2fpv_bench.metrics import min_ade_fde
from t2fpv_bench.raw import sha256_file

#: Distance (metres) beyond which a final point is a miss.
MISS_DISTANCE = 2.0
#: Bootstrap resamples and the seed of their generator.
BOOTSTRAP_SAMPLES = 1000
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class AgentErrors:
    """Per-agent minADE / minFDE [A] of one fold's test split, in the split's row order, with
    the scene of every row [A]."""

    fold: str
    ade: np.ndarray
    fde: np.ndarray
    scene: np.ndarray

    def miss_rate(self, distance: float = MISS_DISTANCE) -> float | None:
        """Share of agents whose minFDE exceeds ``distance`` metres."""
        return float((self.fde > distance).mean()) if self.fde.size else None


def scene_of_rows(scene_start: np.ndarray) -> np.ndarray:
    """The scene index of every row [A] from ``scene_start`` [S+1]."""
    start = np.asarray(scene_start, dtype=np.int64)
    return np.repeat(np.arange(len(start) - 1), np.diff(start))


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
    """Per-agent errors of one fold of a run (``fold_record``: the record's fold dict)."""
    pred, rows = load_predictions(run_dir, fold_record, split)
    gt = np.asarray(split.arrays["gt_fut"])
    ade_p, fde_p = min_ade_fde(pred, gt[rows])
    ade = np.empty(gt.shape[0])
    fde = np.empty(gt.shape[0])
    ade[rows] = ade_p
    fde[rows] = fde_p
    return AgentErrors(fold_record["fold"], ade, fde, scene_of_rows(split.arrays["scene_start"]))


def bootstrap_mean(diffs: dict[str, tuple[np.ndarray, np.ndarray]],
                   samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED,
                   chunk: int = 50) -> dict[str, Any]:
    """Mean of paired per-agent differences with a 95 % percentile bootstrap interval.

    ``diffs`` maps a fold to ``(d [A], scene [A])``.  Scenes are the resampling unit (rows of
    one scene share the ego and the window, so they are not independent): each resample draws
    every fold's scenes with replacement and takes the mean over the drawn rows.  The
    average's interval resamples every fold independently and takes the plain mean of the
    fold means (the fold average of Table III).  Returns ``{"folds": {fold: {mean, lo, hi,
    agents, scenes}}, "average": {mean, lo, hi} | None}``.
    """
    rng = np.random.default_rng(seed)
    boots: dict[str, np.ndarray] = {}
    out: dict[str, Any] = {"folds": {}, "average": None, "samples": samples}
    for fold, (d, scene) in diffs.items():
        d = np.asarray(d, dtype=np.float64)
        scene = np.asarray(scene, dtype=np.int64)
        n_scenes = int(scene.max()) + 1 if scene.size else 0
        sums = np.bincount(scene, weights=d, minlength=n_scenes)
        counts = np.bincount(scene, minlength=n_scenes).astype(np.float64)
        b = np.empty(samples)
        for lo in range(0, samples, chunk):
            hi = min(lo + chunk, samples)
            idx = rng.integers(0, n_scenes, size=(hi - lo, n_scenes))
            b[lo:hi] = sums[idx].sum(axis=1) / counts[idx].sum(axis=1)
        boots[fold] = b
        ci = np.percentile(b, [2.5, 97.5])
        out["folds"][fold] = {"mean": float(d.mean()), "lo": float(ci[0]), "hi": float(ci[1]),
                              "agents": int(d.size), "scenes": n_scenes}
    if len(boots) > 1:
        avg = np.mean(np.stack(list(boots.values())), axis=0)
        ci = np.percentile(avg, [2.5, 97.5])
        out["average"] = {"mean": float(np.mean([v["mean"] for v in out["folds"].values()])),
                          "lo": float(ci[0]), "hi": float(ci[1])}
    return out
