"""Predictions files: K sampled futures per agent, keyed by stable agent ids.

A predictions file is an ``.npz`` (``numpy.savez``, no object arrays, read with
``allow_pickle=False``) holding:

==============  =============  ==================================================================
array           dtype          meaning
==============  =============  ==================================================================
``raw_file``    ``<U``  [A]    raw split file of the agent's scene (e.g. ``eth/test/biwi_eth.txt``)
``window_start`` int64 [A]     frame id of the window's first frame
``ego_id``      int64 [A]      pedestrian id of the scene's ego
``agent_id``    int64 [A]      pedestrian id of the agent (the ego's own id on the ego row)
``pred``        float32 or     K sampled futures, absolute world metres, 12 steps
                float64
                [A, K, 12, 2]
``metadata``    ``<U`` [1]     optional: a JSON object (fold(s), split, dataset hash, plugins, ...)
==============  =============  ==================================================================

Rows may come in any order; they are matched to a dataset split by the id
``(raw_file, window_start, ego_id, agent_id)`` (:func:`match_agents`).  The harness takes the
minimum over K itself.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.batch import PRED_LEN
from t2fpv_bench.dataset.npzio import NpzError, inspect_npz, read_npz, write_npz
from t2fpv_bench.errors import SubmissionError
from t2fpv_bench.jsonio import JSONBoundError, loads_bounded
from t2fpv_bench.metrics import min_ade_fde, missing_fraction, summarize
from t2fpv_bench.tables import plural

KEY_FIELDS = ("raw_file", "window_start", "ego_id", "agent_id")
INT_FIELDS = KEY_FIELDS[1:]
ARRAYS = (*KEY_FIELDS, "pred", "metadata")

#: Fixed upper bound on a predictions file (compressed and uncompressed): 4 GiB.
MAX_BYTES = 4 * 1024**3
#: Per-agent allowance used by :func:`size_bound`: K=20 float64 futures, three int64 ids and a
#: raw file name of up to 256 characters, doubled, plus 16 MiB of slack.
_ROW_BYTES = 20 * PRED_LEN * 2 * 8 + 3 * 8 + 256 * 4
_SLACK = 16 * 1024**2


def size_bound(num_agents: int) -> int:
    """The largest predictions file accepted for a split of ``num_agents`` agents: twice the
    size of the file at K = 20 in float64 (with 256-character file names) plus 16 MiB."""
    return 2 * int(num_agents) * _ROW_BYTES + _SLACK


@dataclass(frozen=True, eq=False)
class Predictions:
    """A loaded predictions file."""

    keys: dict[str, np.ndarray]
    pred: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def num_agents(self) -> int:
        """Number of agent rows."""
        return int(self.pred.shape[0])

    @property
    def k(self) -> int:
        """Number of samples per agent."""
        return int(self.pred.shape[1])


def write_predictions(
    path: str | os.PathLike[str],
    keys: dict[str, Any],
    pred: Any,
    metadata: dict[str, Any] | None = None,
) -> Path:
    """Write a predictions file atomically (temporary file, then ``os.replace``); return its path.

    The bytes depend only on the arrays and metadata (fixed zip timestamps, sorted JSON).

    ``keys`` holds the four id arrays of ``SplitData.agent_keys()``; ``pred`` is [A, K, 12, 2]
    (float64 is kept, anything else is stored as float32).  Invalid input raises
    :class:`~t2fpv_bench.errors.SubmissionError` and writes nothing.
    """
    path = Path(path)
    arrays = _validate(dict(keys), _to_numpy(pred), where="predictions to write")
    if arrays["pred"].dtype != np.float64:
        arrays["pred"] = arrays["pred"].astype(np.float32, copy=False)
    if metadata is not None:
        try:
            arrays["metadata"] = np.array([json.dumps(metadata, sort_keys=True, allow_nan=False)])
        except (TypeError, ValueError) as exc:
            raise SubmissionError(f"predictions metadata is not plain JSON: {exc}") from exc
    write_npz(path, arrays)  # creates the directory (removed again if the write fails)
    return path


def read_predictions(path: str | os.PathLike[str], max_bytes: int = MAX_BYTES) -> Predictions:
    """Load and validate a predictions file (``allow_pickle=False``).

    Raises :class:`~t2fpv_bench.errors.SubmissionError` (one line, naming the file) when the file
    is missing, larger than ``max_bytes`` on disk or once decompressed, not an ``.npz``, holds
    object arrays, misses or adds arrays, has wrong shapes or dtypes, or NaN/Inf predictions.
    """
    path = Path(path)
    if not path.is_file():
        raise SubmissionError(f"{path}: predictions file not found")
    size = path.stat().st_size
    if size > max_bytes:
        raise SubmissionError(
            f"{path}: predictions file is {size} bytes, larger than the {max_bytes}-byte bound"
        )
    if not zipfile.is_zipfile(path):
        raise SubmissionError(f"{path}: not an .npz file (expected numpy.savez output)")
    try:
        # headers first: names, declared dtypes and shapes, sizes, before any allocation
        members = inspect_npz(path, max_bytes=max_bytes)
        names = set(members)
        unknown = sorted(names - set(ARRAYS))
        if unknown:
            raise SubmissionError(
                f"{path}: unexpected array {unknown[0]!r}; expected {', '.join(ARRAYS)}"
            )
        missing = [n for n in (*KEY_FIELDS, "pred") if n not in names]
        if missing:
            raise SubmissionError(f"{path}: missing array {missing[0]!r}")
        declared = {n: np.broadcast_to(np.zeros((), m.dtype), m.shape)
                    for n, m in members.items()}
        _check_layout({k: declared[k] for k in KEY_FIELDS}, declared["pred"], where=str(path))
        arrays = read_npz(path, max_bytes=max_bytes)
    except SubmissionError:
        raise
    except NpzError as exc:
        raise SubmissionError(f"{path}: {exc}") from None
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise SubmissionError(f"{path}: unreadable .npz: {exc}") from None
    metadata: dict[str, Any] = {}
    if "metadata" in arrays:
        meta = arrays.pop("metadata")
        if meta.dtype.kind != "U" or meta.size != 1 or meta.ndim > 1:
            raise SubmissionError(f"{path}: 'metadata' must be one string holding a JSON object")
        try:
            metadata = loads_bounded(str(meta.reshape(-1)[0]))
        except JSONBoundError as exc:  # bounded before parsing: the parser recurses
            raise SubmissionError(f"{path}: 'metadata' is {exc}") from None
        except ValueError as exc:
            raise SubmissionError(f"{path}: 'metadata' is not valid JSON: {exc}") from None
        if not isinstance(metadata, dict):
            raise SubmissionError(f"{path}: 'metadata' must be a JSON object")
    pred = arrays.pop("pred")
    arrays = _validate(arrays, pred, where=str(path))
    return Predictions(
        keys={k: arrays[k] for k in KEY_FIELDS}, pred=arrays["pred"], metadata=metadata, path=path
    )


def match_agents(
    pred_keys: dict[str, np.ndarray], split_keys: dict[str, np.ndarray], where: str = "predictions"
) -> np.ndarray:
    """Return ``rows`` [M] int64: the split row of every prediction row (vectorised join).

    Every split agent must have exactly one prediction and every prediction must name a split
    agent; otherwise :class:`~t2fpv_bench.errors.SubmissionError` says how many ids are
    missing, unknown or duplicated, with one example id.
    """
    n = len(split_keys["agent_id"])
    m = len(pred_keys["agent_id"])
    files, split_f = _factorize(np.asarray(split_keys["raw_file"]))
    pfiles, pinv = _factorize(np.asarray(pred_keys["raw_file"]))
    lookup = {name: i for i, name in enumerate(files.tolist())}
    # an unknown raw file gets a code of its own above every split code
    pcode = np.array(
        [lookup.get(name, len(files) + j) for j, name in enumerate(pfiles.tolist())],
        dtype=np.int64,
    )
    pred_f = pcode[pinv] if len(pcode) else np.zeros(0, np.int64)

    def cols(f: np.ndarray, keys: dict[str, np.ndarray]) -> np.ndarray:
        out = np.empty((len(f), 4), dtype=np.int64)
        out[:, 0] = f
        for j, name in enumerate(INT_FIELDS, start=1):
            out[:, j] = keys[name]
        return out

    both = np.concatenate([cols(split_f, split_keys), cols(pred_f, pred_keys)])
    # sort rows by key; ties keep split rows (source < n) before prediction rows
    new_group = np.ones(n + m, dtype=bool)
    packed = _pack(both)
    if packed is not None:
        order = np.argsort(packed, kind="stable")
        sk = packed[order]
        new_group[1:] = sk[1:] != sk[:-1]
    else:
        source = np.arange(n + m)
        order = np.lexsort((source, both[:, 3], both[:, 2], both[:, 1], both[:, 0]))
        sk = both[order]
        new_group[1:] = (sk[1:] != sk[:-1]).any(axis=1)
    group = np.cumsum(new_group) - 1
    starts = np.flatnonzero(new_group)
    first = order[starts]  # the smallest source index of every group (split rows come first)
    # source index: < n is split row i, >= n is prediction row i - n
    src = order
    is_split = src < n
    n_split = np.bincount(group, weights=is_split, minlength=len(starts)).astype(np.int64)
    n_pred = np.bincount(group, weights=~is_split, minlength=len(starts)).astype(np.int64)

    def example(group_ids: np.ndarray) -> str:
        row = first[group_ids[0]]
        keys, r = (split_keys, row) if row < n else (pred_keys, row - n)
        return (
            f"(raw_file={str(np.asarray(keys['raw_file'])[r])!r}, "
            f"window_start={int(keys['window_start'][r])}, ego_id={int(keys['ego_id'][r])}, "
            f"agent_id={int(keys['agent_id'][r])})"
        )

    dup_split = np.flatnonzero(n_split > 1)
    if dup_split.size:
        raise SubmissionError(
            f"dataset split has {plural(dup_split.size, 'duplicated agent id')}, "
            f"e.g. {example(dup_split)}"
        )
    dup = np.flatnonzero(n_pred > 1)
    if dup.size:
        raise SubmissionError(
            f"{where}: {plural(dup.size, 'agent id appears', 'agent ids appear')} more than "
            f"once, e.g. {example(dup)}"
        )
    unknown = np.flatnonzero((n_pred == 1) & (n_split == 0))
    if unknown.size:
        raise SubmissionError(
            f"{where}: {unknown.size} predictions name no agent of the dataset split, "
            f"e.g. {example(unknown)}"
        )
    missing = np.flatnonzero((n_split == 1) & (n_pred == 0))
    if missing.size:
        raise SubmissionError(
            f"{where}: {missing.size:,} of {plural(n, 'agent')} of the dataset split have no "
            f"prediction, e.g. {example(missing)}"
        )
    rows = np.empty(m, dtype=np.int64)
    pred_sorted = ~is_split
    rows[src[pred_sorted] - n] = first[group[pred_sorted]]
    return rows


def _factorize(values: np.ndarray, max_scans: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(uniques, codes)`` with ``uniques[codes] == values``.

    Raw file names take few distinct values, so up to ``max_scans`` equality scans (no string
    sort) label them; any remaining values are labelled by ``np.unique``.
    """
    values = values.reshape(-1)
    codes = np.full(len(values), -1, dtype=np.int64)
    uniques: list[Any] = []
    rest = np.arange(len(values))
    sub = values
    while rest.size and len(uniques) < max_scans:
        eq = sub == sub[0]
        codes[rest[eq]] = len(uniques)
        uniques.append(sub[0])
        rest = rest[~eq]
        sub = values[rest]
    if rest.size:
        u, inv = np.unique(sub, return_inverse=True)
        codes[rest] = len(uniques) + inv.reshape(-1)
        uniques.extend(u.tolist())
    return np.array(uniques, dtype=values.dtype), codes


def _pack(cols: np.ndarray) -> np.ndarray | None:
    """Pack the integer columns of ``cols`` [N, C] into one int64 sort key preserving their
    lexicographic order, or return None when their ranges do not fit in 62 bits."""
    if cols.shape[0] == 0:
        return np.zeros(0, np.int64)
    lo = cols.min(axis=0)
    spans = [int(h) - int(low) + 1 for h, low in zip(cols.max(axis=0), lo, strict=True)]
    total = 1
    for span in spans:
        total *= span
    if total >= 2**62:
        return None
    key = np.zeros(cols.shape[0], dtype=np.int64)
    for j, span in enumerate(spans):
        key *= span
        key += cols[:, j] - lo[j]
    return key


def _validate(keys: dict[str, Any], pred: np.ndarray, where: str) -> dict[str, np.ndarray]:
    out = _check_layout(keys, pred, where)
    pred, raw = out["pred"], out["raw_file"]
    bad = _first_nonfinite(pred)
    if bad is not None:
        raise SubmissionError(
            f"{where}: 'pred' holds NaN or Inf, first at row {bad} "
            f"(raw_file={str(raw[bad])!r}, window_start={int(out['window_start'][bad])}, "
            f"ego_id={int(out['ego_id'][bad])}, agent_id={int(out['agent_id'][bad])})"
        )
    return out


def _check_layout(keys: dict[str, Any], pred: np.ndarray, where: str) -> dict[str, np.ndarray]:
    """Check the id arrays' and ``pred``'s dtypes and shapes (not their values); return them
    with the ids as int64."""
    missing = [k for k in KEY_FIELDS if k not in keys]
    if missing:
        raise SubmissionError(f"{where}: missing id array {missing[0]!r}")
    extra = sorted(set(keys) - set(KEY_FIELDS))
    if extra:
        raise SubmissionError(f"{where}: unexpected id array {extra[0]!r}")
    pred = np.asarray(pred)
    if pred.ndim != 4 or pred.shape[2:] != (PRED_LEN, 2) or pred.shape[1] < 1:
        raise SubmissionError(
            f"{where}: 'pred' has shape {tuple(pred.shape)}, expected [A, K, {PRED_LEN}, 2]"
        )
    if pred.dtype not in (np.float32, np.float64):
        raise SubmissionError(
            f"{where}: 'pred' has dtype {pred.dtype}, expected float32 or float64"
        )
    a = pred.shape[0]
    out: dict[str, np.ndarray] = {}
    raw = np.asarray(keys["raw_file"])
    if raw.dtype.kind != "U":
        raise SubmissionError(
            f"{where}: 'raw_file' has dtype {raw.dtype}, expected a unicode string array (<U)"
        )
    out["raw_file"] = raw
    for name in INT_FIELDS:
        arr = np.asarray(keys[name])
        if arr.dtype.kind not in "iu":
            raise SubmissionError(f"{where}: {name!r} has dtype {arr.dtype}, expected int64")
        out[name] = arr.astype(np.int64, copy=False)
    for name, arr in out.items():
        if arr.shape != (a,):
            raise SubmissionError(
                f"{where}: {name!r} has shape {tuple(arr.shape)}, expected ({a},) like 'pred'"
            )
    out["pred"] = pred
    return out


def _first_nonfinite(pred: np.ndarray, chunk: int = 16384) -> int | None:
    for lo in range(0, pred.shape[0], chunk):
        ok = np.isfinite(pred[lo : lo + chunk]).reshape(min(chunk, pred.shape[0] - lo), -1)
        row_ok = ok.all(axis=1)
        if not row_ok.all():
            return lo + int(np.argmin(row_ok))
    return None


def _to_numpy(value: Any) -> np.ndarray:
    if type(value).__module__.startswith("torch"):
        return value.detach().cpu().numpy()
    return np.asarray(value)


def row_folds(raw_file: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the fold and split of every row, read off ``raw_file`` (``<fold>/<split>/<file>``;
    ``""`` where the name has no such prefix)."""
    names, inv = _factorize(np.asarray(raw_file))
    parts = [str(n).split("/") for n in names]
    folds = np.array([p[0] if len(p) >= 3 else "" for p in parts] or [""])
    splits = np.array([p[1] if len(p) >= 3 else "" for p in parts] or [""])
    return folds[inv], splits[inv]


def score_split(
    preds: Predictions,
    rows: np.ndarray | slice | None,
    split_data: Any,
    where: str = "predictions",
) -> dict[str, Any]:
    """Score the prediction rows ``rows`` (indices or a slice; all when None) against one
    dataset split.

    ``split_data`` is a ``SplitData`` (``agent_keys()`` and ``arrays`` with ``gt_fut``,
    ``is_ego``, ``valid``).  Matching is by stable id (:func:`match_agents`); the minimum over K
    is taken here.  Returns :func:`t2fpv_bench.metrics.summarize` of the split.
    """
    if rows is not None and not isinstance(rows, slice):
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size and rows[-1] - rows[0] + 1 == rows.size and (np.diff(rows) == 1).all():
            rows = slice(int(rows[0]), int(rows[-1]) + 1)  # a view, not a copy of the futures
    keys = preds.keys if rows is None else {k: v[rows] for k, v in preds.keys.items()}
    pred = preds.pred if rows is None else preds.pred[rows]
    split_rows = match_agents(keys, split_data.agent_keys(), where=where)
    arrays = split_data.arrays
    gt_fut = np.asarray(arrays["gt_fut"])
    ade_p, fde_p = min_ade_fde(pred, gt_fut[split_rows])
    n = gt_fut.shape[0]
    ade = np.empty(n)
    fde = np.empty(n)
    ade[split_rows] = ade_p
    fde[split_rows] = fde_p
    return summarize(ade, fde, arrays["is_ego"], missing_fraction(arrays["valid"]))
