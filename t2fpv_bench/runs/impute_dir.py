"""The directory ``t2fpv-bench impute --out DIR`` writes, and reading it back.

```
run.json            the identity (kind "impute", plugins, configs, options, profile, seed,
                    threads, dataset) and its fingerprint (runs.identity, as a run's)
folds/<fold>.json   one finished fold: the numbers `impute` prints for it, the fingerprint, and
                    `errors` / `errors_sha256` naming its errors file
errors/<fold>.npz   the per-point history errors those numbers average (ERRORS_LAYOUT)
```

An errors file holds one row per detection row of the fold's test split (ego rows, complete,
are left out), in the split's row order, with the row's stable agent id, the position of each
of its 8 history points (:data:`~t2fpv_bench.metrics.POSITIONS`), the distance of every point
of the imputed and of the final history to the GT history, and the row's cluster for every
resampling unit of :data:`~t2fpv_bench.reports.agents.CLUSTERS` (from
:func:`~t2fpv_bench.reports.agents.row_clusters`, over the whole split), so that intervals
can be computed later without the dataset or the plugins.  The fold's numbers are
:func:`~t2fpv_bench.metrics.summarize_history` of exactly these arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.arrays import to_numpy
from t2fpv_bench.constants import OBS_LEN
from t2fpv_bench.dataset.npzio import Layout, NpzError, read_npz, write_npz
from t2fpv_bench.errors import BenchError
from t2fpv_bench.jsonio import read_json, write_json_atomic
from t2fpv_bench.metrics import history_distances, history_positions
from t2fpv_bench.raw import FOLDS, sha256_file
from t2fpv_bench.reports.agents import CLUSTERS, row_clusters
from t2fpv_bench.runs.identity import IDENTITY_NAME

#: ``run.json``'s ``kind`` in an impute directory.
KIND = "impute"
#: The arrays of ``errors/<fold>.npz``: name -> (dtype, trailing shape); D rows.
ERRORS_LAYOUT: Layout = {
    "raw_file": ("str", ()),  # [D] the stable agent id: raw file, window start, ego, agent
    "window_start": ("int64", ()),
    "ego_id": ("int64", ()),
    "agent_id": ("int64", ()),
    "position": ("int8", (OBS_LEN,)),  # [D, 8] index into metrics.POSITIONS (0: observed)
    "imputed": ("float64", (OBS_LEN,)),  # [D, 8] distance (m) of the imputer's history
    "final": ("float64", (OBS_LEN,)),  # [D, 8] ... of the final one (after the corrector)
    **{unit: ("int64", ()) for unit in CLUSTERS},  # [D] cluster id of every unit
}
#: The agent-id arrays of an errors file.
KEY_ARRAYS = ("raw_file", "window_start", "ego_id", "agent_id")
#: Bytes an errors file may hold per row (a raw file name of up to 256 characters included).
_ROW_BYTES = 4 * 256 + 3 * 8 + OBS_LEN * (1 + 2 * 8) + len(CLUSTERS) * 8


class ImputeDirError(BenchError):
    """An impute directory is missing, of another kind, or its files do not match."""


def point_errors(split: Any, imputed: Any, final: Any) -> dict[str, np.ndarray]:
    """The :data:`ERRORS_LAYOUT` arrays of a test ``split`` (``SplitData``) whose histories
    [A, 8, 2] were ``imputed`` by the imputer and ``final`` after the corrector (the same
    when there is none): its detection rows, in row order."""
    a = split.arrays
    det = ~np.asarray(a["is_ego"], dtype=bool)
    gt = np.asarray(a["gt_hist"])[det]
    out = {k: np.asarray(v)[det] for k, v in split.agent_keys().items()}
    out["position"] = history_positions(np.asarray(a["valid"])[det])
    out["imputed"] = history_distances(to_numpy(imputed)[det], gt)
    out["final"] = out["imputed"] if final is imputed else history_distances(
        to_numpy(final)[det], gt)
    clusters = row_clusters(split)
    out.update({unit: clusters[unit][det] for unit in CLUSTERS})
    return out


def write_fold(run_dir: Path, fold: str, result: dict[str, Any], errors: dict[str, np.ndarray],
               fingerprint: str) -> dict[str, Any]:
    """Write ``errors/<fold>.npz`` and then ``folds/<fold>.json`` (``result`` with the
    fingerprint and the errors file's name and sha256), each atomically; return ``result`` with
    ``errors`` and ``errors_sha256``."""
    rel = Path("errors") / f"{fold}.npz"
    write_npz(Path(run_dir) / rel, {name: errors[name] for name in ERRORS_LAYOUT})
    out = {**result, "errors": rel.as_posix(),
           "errors_sha256": sha256_file(Path(run_dir) / rel)}
    write_json_atomic({"fingerprint": fingerprint, **out}, Path(run_dir) / "folds" / f"{fold}.json")
    return out


def finished_fold(run_dir: Path, fold: str, fingerprint: str) -> dict[str, Any] | None:
    """The result of ``fold`` as an earlier ``impute`` with this ``fingerprint`` wrote it
    (without the fingerprint), or None: no fold file, a damaged one, another fingerprint, or an
    errors file missing or changed since."""
    path = Path(run_dir) / "folds" / f"{fold}.json"
    if not path.is_file():
        return None
    try:
        rec = read_json(path)
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("fingerprint") != fingerprint:
        return None
    errors = Path(run_dir) / str(rec.get("errors", ""))
    if not errors.is_file() or sha256_file(errors) != rec.get("errors_sha256"):
        return None
    return {k: v for k, v in rec.items() if k != "fingerprint"}


@dataclass(frozen=True)
class ImputeRun:
    """An impute directory read back: its identity (``run.json``) and its finished folds
    (``folds/<fold>.json`` of that identity's fingerprint), in :data:`FOLDS` order."""

    dir: Path
    identity: dict[str, Any]
    folds: dict[str, dict[str, Any]]

    @property
    def label(self) -> str:
        """``imputer`` or ``imputer + corrector``, with ``(options)`` when any were given."""
        parts = []
        for kind in ("imputer", "corrector"):
            desc = self.identity["plugins"].get(kind)
            if desc is None:
                continue
            opts = self.identity.get("plugin_options", {}).get(kind) or {}
            given = ", ".join(f"{k}={v}" for k, v in sorted(opts.items()))
            parts.append(desc["name"] + (f" ({given})" if given else ""))
        return " + ".join(parts)

    def errors(self, fold: str) -> dict[str, np.ndarray]:
        """The :data:`ERRORS_LAYOUT` arrays of ``fold``; the file must be the one its fold file
        names (sha256), and every array must have the fold's detection rows."""
        rec = self.folds[fold]
        path = self.dir / str(rec["errors"])
        if not path.is_file():
            raise ImputeDirError(f"{path}: errors file of fold {fold} not found (its fold file "
                                 "lists it)")
        if sha256_file(path) != rec["errors_sha256"]:
            raise ImputeDirError(f"{path}: sha256 differs from its fold file's "
                                 f"{rec['errors_sha256'][:12]}... (the file changed since)")
        rows = int(rec["num_det_rows"])
        try:
            arrays = read_npz(path, max_bytes=rows * _ROW_BYTES + (1 << 20),
                              layout=ERRORS_LAYOUT, names=list(ERRORS_LAYOUT))
        except (NpzError, OSError, ValueError, KeyError) as exc:
            raise ImputeDirError(f"{path}: unreadable errors file: {exc}") from None
        bad = [k for k, v in arrays.items() if v.shape[0] != rows]
        if bad:
            raise ImputeDirError(f"{path}: {bad[0]!r} has {arrays[bad[0]].shape[0]} rows, "
                                 f"expected the fold's {rows} detection rows")
        return arrays


def read_impute_run(run_dir: str | Path) -> ImputeRun:
    """The impute directory ``run_dir`` (written by ``impute --out``); a directory without
    its ``run.json``, or of a ``run``, raises :class:`ImputeDirError`."""
    run_dir = Path(run_dir)
    path = run_dir / IDENTITY_NAME
    if not path.is_file():
        raise ImputeDirError(f"{run_dir}: not an impute directory (no {IDENTITY_NAME}; "
                             "write one with t2fpv-bench impute --out DIR)")
    try:
        identity = read_json(path)
    except (OSError, ValueError) as exc:
        raise ImputeDirError(f"{path}: unreadable ({exc})") from None
    if not isinstance(identity, dict) or identity.get("kind") != KIND:
        raise ImputeDirError(f"{run_dir}: not an impute directory (its {IDENTITY_NAME} is "
                             "not of t2fpv-bench impute --out; a run directory of "
                             "t2fpv-bench run holds no per-point history errors)")
    fingerprint = identity.get("fingerprint")
    folds = {}
    for fold in FOLDS:
        fpath = run_dir / "folds" / f"{fold}.json"
        if not fpath.is_file():
            continue
        try:
            rec = read_json(fpath)
        except (OSError, ValueError) as exc:
            raise ImputeDirError(f"{fpath}: unreadable ({exc})") from None
        if isinstance(rec, dict) and rec.get("fingerprint") == fingerprint:
            folds[fold] = rec
    return ImputeRun(run_dir, identity, folds)
