"""Trajectory-prediction metrics, as the T2FPV reference computes them.

* :func:`min_ade_fde`: per agent, minADE_K (mean L2 error over the 12 future steps, minimum over
  the K samples) and minFDE_K (final-step L2 error, minimum over K taken independently).
* :func:`summarize`: pooled means over every agent of a split (ego included, not per scene),
  medians, ego and detections separately, and slices by the fraction of missing history points.
* :func:`history_error`: mean displacement between an imputed and the ground-truth history
  (from :func:`history_distances` per point and :func:`history_positions`, the place of each
  missing point in its row).
* :func:`fold_average`: the plain mean of per-fold values.

Everything is vectorised and works in chunks of agents, so memory stays bounded for large splits.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from t2fpv_bench.arrays import to_numpy
from t2fpv_bench.constants import OBS_LEN, PRED_LEN, K
from t2fpv_bench.errors import BenchError

__all__ = ["HISTORY_KEYS", "POSITIONS", "K", "SLICES", "MetricInputError", "fold_average",
           "history_distances", "history_error", "history_positions", "min_ade_fde",
           "missing_fraction", "summarize", "summarize_history"]

#: Missing-history slices: (label, lower bound exclusive, upper bound inclusive); the first slice
#: is "no missing point" (fraction exactly 0).
SLICES: tuple[tuple[str, float, float], ...] = (
    ("0", -math.inf, 0.0),
    ("(0, 0.25]", 0.0, 0.25),
    ("(0.25, 0.5]", 0.25, 0.5),
    ("(0.5, 1]", 0.5, math.inf),
)

#: Agents per chunk in :func:`min_ade_fde` (bounds temporary memory to a few MB).
CHUNK_AGENTS = 1024


class MetricInputError(BenchError, ValueError):
    """Arrays handed to a metric have the wrong shape or hold NaN/Inf."""


def min_ade_fde(
    pred: np.ndarray, gt_fut: np.ndarray, chunk: int = CHUNK_AGENTS
) -> tuple[np.ndarray, np.ndarray]:
    """Return per-agent ``(min_ade, min_fde)`` [A] float64 for ``pred`` [A, K, 12, 2] against
    ``gt_fut`` [A, 12, 2] (world metres).

    The two minima over K are taken independently (the sample with the best ADE need not be the
    one with the best FDE).  NaN or Inf anywhere in ``pred`` or ``gt_fut`` raises
    :class:`MetricInputError` naming the first offending agent row.
    """
    pred = np.asarray(pred)
    gt_fut = np.asarray(gt_fut)
    if pred.ndim != 4 or pred.shape[2:] != (PRED_LEN, 2) or pred.shape[1] < 1:
        raise MetricInputError(
            f"predictions have shape {tuple(pred.shape)}, "
            f"expected [A, K, {PRED_LEN}, 2] with K >= 1"
        )
    a = pred.shape[0]
    if gt_fut.shape != (a, PRED_LEN, 2):
        raise MetricInputError(
            f"ground-truth future has shape {tuple(gt_fut.shape)}, expected ({a}, {PRED_LEN}, 2)"
        )
    _check_finite(gt_fut, "ground-truth future", 0)
    ade = np.empty(a, dtype=np.float64)
    fde = np.empty(a, dtype=np.float64)
    chunk = max(int(chunk), 1)
    for lo in range(0, a, chunk):
        hi = min(lo + chunk, a)
        sq = np.subtract(pred[lo:hi], gt_fut[lo:hi, None], dtype=np.float64)  # [c, K, 12, 2]
        sq *= sq
        dist = sq[..., 0] + sq[..., 1]
        np.sqrt(dist, out=dist)  # [c, K, 12] L2 error per sample and step
        per_sample = dist.sum(axis=2) / PRED_LEN
        # NaN/Inf anywhere in a row makes its sum over samples non-finite
        if not np.isfinite(per_sample.sum(axis=1)).all():
            _check_finite(np.asarray(pred[lo:hi]), "predictions", lo)
            raise MetricInputError(
                f"predictions overflow float64 near agent row {lo} (values of 1e150 m or more); "
                "expected world coordinates in metres"
            )
        ade[lo:hi] = per_sample.min(axis=1)
        fde[lo:hi] = dist[:, :, -1].min(axis=1)
    return ade, fde


def missing_fraction(valid: np.ndarray) -> np.ndarray:
    """Return the fraction of missing (invalid) history points per agent, [A] float64."""
    valid = np.asarray(valid, dtype=bool)
    return (~valid).sum(axis=1) / valid.shape[1]


def summarize(
    ade: np.ndarray, fde: np.ndarray, is_ego: np.ndarray, missing_frac: np.ndarray
) -> dict[str, Any]:
    """Pool per-agent errors over every agent of a split.

    Returns ``min_ade``, ``min_fde`` (means over all agents, ego included), ``median_ade``,
    ``median_fde``, ``ego_min_ade``, ``ego_min_fde``, ``det_min_ade``, ``det_min_fde``,
    ``num_agents``, ``num_ego``, ``num_dets`` and ``slices``: for each slice of
    :data:`SLICES` (by the agent's fraction of missing history points; egos have 0) a dict with
    ``count``, ``min_ade``, ``min_fde``.  A mean over no agent is ``None``.
    """
    ade = np.asarray(ade, dtype=np.float64)
    fde = np.asarray(fde, dtype=np.float64)
    is_ego = np.asarray(is_ego, dtype=bool)
    missing_frac = np.asarray(missing_frac, dtype=np.float64)
    n = ade.shape[0]
    for name, arr in (("fde", fde), ("is_ego", is_ego), ("missing_frac", missing_frac)):
        if arr.shape != (n,):
            raise MetricInputError(f"{name} has shape {tuple(arr.shape)}, expected ({n},)")
    out: dict[str, Any] = {
        "min_ade": _mean(ade),
        "min_fde": _mean(fde),
        "median_ade": float(np.median(ade)) if n else None,
        "median_fde": float(np.median(fde)) if n else None,
        "ego_min_ade": _mean(ade[is_ego]),
        "ego_min_fde": _mean(fde[is_ego]),
        "det_min_ade": _mean(ade[~is_ego]),
        "det_min_fde": _mean(fde[~is_ego]),
        "num_agents": int(n),
        "num_ego": int(is_ego.sum()),
        "num_dets": int((~is_ego).sum()),
    }
    slices: dict[str, dict[str, Any]] = {}
    for label, lo, hi in SLICES:
        sel = (missing_frac > lo) & (missing_frac <= hi)
        slices[label] = {
            "count": int(sel.sum()),
            "min_ade": _mean(ade[sel]),
            "min_fde": _mean(fde[sel]),
        }
    out["slices"] = slices
    return out


#: Where a history point lies in its row (:func:`history_positions` gives the index): an
#: observed point, or a missing one before the first valid point (extrapolated backwards),
#: between two valid points (inside a gap) or after the last one (extrapolated forwards).
POSITIONS = ("observed", "before_first", "between", "after_last")
#: The keys of :func:`history_error`: every point, the missing points, and the missing points by
#: position.
HISTORY_KEYS = ("all", "missing", *POSITIONS[1:])


def history_positions(valid: np.ndarray) -> np.ndarray:
    """The position of every history point, [A, 8] int8 indices into :data:`POSITIONS`, from
    ``valid`` [A, 8]: 0 where valid, else 1 (before the row's first valid point), 2 (between
    valid points) or 3 (after its last valid point; also every point of a row with none)."""
    valid = np.asarray(valid, dtype=bool)
    seen_before = np.cumsum(valid, axis=1) > 0  # a valid point at or before this step
    seen_after = np.cumsum(valid[:, ::-1], axis=1)[:, ::-1] > 0  # ... at or after it
    pos = np.full(valid.shape, 3, dtype=np.int8)
    pos[seen_after & ~seen_before] = 1
    pos[seen_after & seen_before] = 2
    pos[valid] = 0
    return pos


def history_distances(history: np.ndarray, gt_hist: np.ndarray) -> np.ndarray:
    """Euclidean distance of every point of ``history`` to ``gt_hist`` (both [A, 8, 2], world
    metres): [A, 8] float64.  NaN or Inf in ``history`` raises :class:`MetricInputError`."""
    history = to_numpy(history).astype(np.float64, copy=False)
    gt_hist = np.asarray(gt_hist, dtype=np.float64)
    expected = (gt_hist.shape[0], OBS_LEN, 2)
    if history.shape != expected or gt_hist.shape != expected:
        raise MetricInputError(
            f"history_error got history {tuple(history.shape)}, gt_hist {tuple(gt_hist.shape)}; "
            f"expected {expected}, {expected}"
        )
    _check_finite(history, "history", 0)
    return np.sqrt(((history - gt_hist) ** 2).sum(axis=-1))


def summarize_history(dist: np.ndarray, position: np.ndarray) -> dict[str, float | None]:
    """The :func:`history_error` dict of per-point distances ``dist`` [A, 8] and their
    positions ``position`` [A, 8] (:func:`history_positions`): the mean over every point
    (``all``), over the missing ones (``missing``, position > 0) and over each position of
    :data:`POSITIONS` but ``observed``; a mean over no point is ``None``."""
    dist = np.asarray(dist, dtype=np.float64)
    position = np.asarray(position)
    if position.shape != dist.shape:
        raise MetricInputError(f"history positions have shape {tuple(position.shape)}, "
                               f"expected {tuple(dist.shape)}")
    out = {"all": _mean(dist.ravel()), "missing": _mean(dist[position > 0])}
    for code, name in enumerate(POSITIONS[1:], start=1):
        out[name] = _mean(dist[position == code])
    return out


def history_error(
    history: np.ndarray, gt_hist: np.ndarray, valid: np.ndarray
) -> dict[str, float | None]:
    """Mean Euclidean distance between ``history`` and ``gt_hist`` [A, 8, 2].

    ``all`` averages over every point, ``missing`` over the points where ``valid`` [A, 8] is
    False only (``None`` when there is none).  Over detection rows, ``all`` is the reference's
    "Det MSE" (a mean distance, not squared).  The missing points are also split by where they
    lie in their row (:func:`history_positions`): ``before_first`` (before the first valid
    point: extrapolated backwards), ``between`` (inside a gap), ``after_last`` (after the last
    valid point: extrapolated forwards); a row without any valid point counts as
    ``after_last``.
    """
    valid = np.asarray(valid, dtype=bool)
    a = np.shape(gt_hist)[0]
    if valid.shape != (a, OBS_LEN):
        raise MetricInputError(
            f"history_error got history {tuple(np.shape(history))}, gt_hist "
            f"{tuple(np.shape(gt_hist))}, valid {tuple(valid.shape)}; expected "
            f"{(a, OBS_LEN, 2)}, {(a, OBS_LEN, 2)}, {(a, OBS_LEN)}"
        )
    return summarize_history(history_distances(history, gt_hist), history_positions(valid))


def detection_history_error(history: np.ndarray, gt_hist: np.ndarray, valid: np.ndarray,
                            is_ego: np.ndarray) -> dict[str, float | None]:
    """:func:`history_error` over the detection rows only (``is_ego`` [A] False): the history
    error `impute` reports (and, with the linear imputer, the paper's "Det MSE"); ego rows,
    whose history is complete, would only add zeros."""
    det = ~np.asarray(is_ego, dtype=bool)
    return history_error(to_numpy(history)[det], np.asarray(gt_hist)[det],
                         np.asarray(valid)[det])


def fold_average(per_fold: Mapping[str, Any]) -> Any:
    """Average per-fold results: the plain mean of the fold values.

    ``per_fold`` maps fold name to a number or to a (nested) dict of numbers such as the output
    of :func:`summarize`.  Counts (keys ``count`` and ``num_*``) are summed, other numbers are
    averaged; a value that is ``None`` in any fold gives ``None``.  All folds must have the same
    keys.
    """
    if not per_fold:
        raise MetricInputError("fold_average needs at least one fold")
    return _average(list(per_fold.values()), key="", where="")


def _average(values: list[Any], key: str, where: str) -> Any:
    first = values[0]
    if isinstance(first, Mapping):
        keys = list(first)
        for v in values[1:]:
            if not isinstance(v, Mapping) or list(v) != keys:
                raise MetricInputError(f"fold results differ in their keys at {where or 'top'}")
        return {
            k: _average([v[k] for v in values], key=k, where=f"{where}.{k}".lstrip("."))
            for k in keys
        }
    if any(v is None for v in values):
        return None
    if any(isinstance(v, bool) or not isinstance(v, (int, float, np.number)) for v in values):
        raise MetricInputError(f"fold results hold a non-numeric value at {where}")
    if key == "count" or key.startswith("num_"):
        return int(sum(int(v) for v in values))
    return float(np.mean(np.asarray(values, dtype=np.float64)))


def _mean(values: np.ndarray) -> float | None:
    return float(values.mean()) if values.size else None


def _check_finite(arr: np.ndarray, what: str, offset: int) -> None:
    finite = np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)
    if not finite.all():
        row = int(np.argmin(finite)) + offset
        bad = int((~finite).sum())
        raise MetricInputError(
            f"{what} hold NaN or Inf (first at agent row {row}; {bad} rows in this chunk); "
            "expected finite world coordinates"
        )
