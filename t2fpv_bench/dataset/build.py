"""Build the frozen FPV dataset from the raw split files (all 5 folds x 3 splits).

Plan: read the 74 split files; every distinct raw content (by sha256) is windowed once; train and
val keep the location-balanced subsample (:mod:`.balance`), test keeps every window.  ``sim``
first estimates every fold's Kalman noise from its train split
(:mod:`~t2fpv_bench.card.kalman_fit`).  The union of the windows any fold/split needs is then
perceived ONCE per distinct content, in work units of at most :data:`CHUNK` windows (run in a
process pool); within a unit the windows each fold needs are tracked with that fold's noise and
assembled; then every fold/split picks its scenes.  Work units and their seeds depend only on the
raw data and the seed, and results are put together in unit order, so the bytes do not depend on
the number of workers.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench import __version__
from t2fpv_bench.atomic import check_output_dir, write_bytes_atomic
from t2fpv_bench.card.diagnostics import split_diagnostics
from t2fpv_bench.card.split_card import split_card
from t2fpv_bench.card.table2 import (
    AMOTA_DIST,
    COUNT_FIELDS,
    IOU_MIN,
    TRACK_SCORE_GRID,
    amota_amotp,
    summarize_detections,
)
from t2fpv_bench.card.tracking_eval import (
    EVAL_WINDOWS,
    MAX_DIST,
    amota_group_counts,
    group_counts,
    group_detection_records,
    summarize_counts,
)
from t2fpv_bench.dataset import balance
from t2fpv_bench.dataset.assemble import (
    MIN_PIXELS,
    MIN_TRACK_POINTS,
    MIN_VISIBLE_FRAMES,
    Scenes,
    assemble_bev,
    assemble_sim,
    concat_scenes,
)
from t2fpv_bench.dataset.format import (
    BUILDER_VERSION,
    FORMAT_VERSION,
    MANIFEST,
    SPLIT_ARRAYS,
    build_environment,
    content_hash,
)
from t2fpv_bench.dataset.ladder import PERCEIVED_RUNGS, assemble_rung
from t2fpv_bench.dataset.npzio import write_npz
from t2fpv_bench.dataset.partial import PARTIAL_LOCK, clean_stale_partials, lock_partial
from t2fpv_bench.dataset.plan import Content, SplitPlan, plan_splits
from t2fpv_bench.dataset.pool import run_pool
from t2fpv_bench.dataset.windows import SEQ_LEN
from t2fpv_bench.errors import DatasetError
from t2fpv_bench.jsonio import jsonable
from t2fpv_bench.raw import FOLDS, RawTrajectories

#: Perception sources: ``sim``, ``bev`` and the intermediate rungs of the ablation ladder
#: (:mod:`.ladder`: ``fov``, ``occlusion``, ``detector``).
SOURCES = ("sim", "bev", *PERCEIVED_RUNGS)
#: Most windows per work unit (fixed, so units do not depend on the worker count).
CHUNK = 1024
#: Most windows scored by the tracker metrics as one motmetrics sequence (speed only: the counts
#: of a group equal the sums of its windows' counts).
EVAL_GROUP = 32


@dataclass(frozen=True)
class _FoldPart:
    """The windows of a work unit one fold needs, and how that fold tracks and scores them."""

    fold: str
    rows: np.ndarray  # indices into the unit's windows, increasing
    eval_groups: list[np.ndarray]  # windows to score the tracker on (indices into ``rows``)
    eval_sigs: list[int]  # per group: bit mask of the fold's splits (plan index) scoring it
    noise: Any  # the fold's KalmanNoise (``sim``; None: the fixed noise of the params)


@dataclass(frozen=True)
class _Unit:
    """One work unit: a chunk of windows of one distinct raw content."""

    content: str  # content key: values sha256 (and the step time where not the usual)
    chunk: int
    traj: RawTrajectories
    windows: np.ndarray  # int64 [n, 2] (ego col, start row)
    parts: list[_FoldPart]  # per fold needing some of them, in FOLDS order
    source: str
    params: Any
    seed: int  # perception draws per (seed, raw content, ego, frame): the same in every unit


#: What a unit gives one fold: its scenes, and per evaluation group its tracker counts, its
#: AMOTA counts per track-score threshold and its detection records.
_PartResult = tuple[Scenes, np.ndarray, np.ndarray, list[dict[str, Any]]]


def _run_unit(unit: _Unit) -> list[_PartResult]:
    """Perceive one work unit once; track and assemble every fold's windows of it."""
    no_counts = (np.zeros((0, len(COUNT_FIELDS))),
                 np.zeros((0, len(TRACK_SCORE_GRID), len(COUNT_FIELDS))), [])
    if unit.source == "bev":
        from t2fpv_bench.perception import scene_headings

        table = scene_headings(unit.traj, unit.params)
        scenes = assemble_bev(unit.traj, unit.windows, table)
        return [(scenes.select(part.rows), *no_counts) for part in unit.parts]
    from t2fpv_bench.perception import observe_windows, track_detections

    dets = observe_windows(unit.traj, unit.windows, unit.params, unit.seed)
    if unit.source in PERCEIVED_RUNGS:  # the ladder's rungs below sim: no tracker, no folds
        from t2fpv_bench.perception import scene_headings

        table = scene_headings(unit.traj, unit.params)
        scenes = assemble_rung(unit.source, unit.traj, unit.windows, dets, table)
        return [(scenes.select(part.rows), *no_counts) for part in unit.parts]
    out: list[_PartResult] = []
    for part in unit.parts:
        windows = unit.windows[part.rows]
        perc = track_detections(dets.select(part.rows), unit.traj, unit.params, part.noise)
        scenes = assemble_sim(unit.traj, windows, perc)
        counts = group_counts(unit.traj, windows, perc, part.eval_groups)
        amota = amota_group_counts(unit.traj, windows, perc, part.eval_groups)
        records = group_detection_records(unit.traj, windows, part.eval_groups, unit.params,
                                          unit.seed)
        out.append((scenes, counts, amota, records))
    return out


def _default_params(params: Any) -> Any:
    if params is not None:
        return params
    from t2fpv_bench.perception.params import PerceptionParams

    return PerceptionParams()


def _eval_groups(sig: np.ndarray) -> tuple[list[np.ndarray], list[int]]:
    """Group the scored windows of a unit by the set of splits scoring them, in index order,
    at most :data:`EVAL_GROUP` windows a group."""
    groups: list[np.ndarray] = []
    sigs: list[int] = []
    for value in np.unique(sig[sig != 0]):
        idx = np.nonzero(sig == value)[0]
        for lo in range(0, len(idx), EVAL_GROUP):
            groups.append(idx[lo:lo + EVAL_GROUP])
            sigs.append(int(value))
    return groups, sigs


def _units(contents: dict[str, Content], plans: list[SplitPlan], source: str, params: Any,
           seed: int, noise: dict[str, Any]) -> list[_Unit]:
    """The work units of every content (chunks of its needed windows), each with the part of
    every fold that needs some of its windows."""
    fold_mask = {fold: 0 for fold in FOLDS}
    for i, plan in enumerate(plans):
        fold_mask[plan.fold] |= 1 << i
    units = []
    for sha, c in contents.items():
        need = np.nonzero(c.needed)[0]
        for chunk, lo in enumerate(range(0, len(need), CHUNK)):
            idx = need[lo:lo + CHUNK]
            parts = []
            for fold in FOLDS:
                if fold not in c.fold_needed:
                    continue
                rows = np.nonzero(c.fold_needed[fold][idx])[0]
                if not len(rows):
                    continue
                sig = c.eval_sig[idx[rows]] & np.int64(fold_mask[fold])
                groups, sigs = _eval_groups(sig) if source == "sim" else ([], [])
                parts.append(_FoldPart(fold, rows, groups, sigs, noise.get(fold)))
            units.append(_Unit(sha, chunk, c.traj, c.windows[idx], parts, source, params,
                               int(seed)))
    return units


def _split_arrays(plan: SplitPlan, contents: dict[str, Content],
                  scenes: dict[tuple[str, str], Scenes],
                  union_index: dict[tuple[str, str], np.ndarray]
                  ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The arrays of a split's file and its rows' ``own_points`` (for the card)."""
    parts: list[Scenes] = []
    file_index, window_start, ego_id = [], [], []
    for i, (sha, rows) in enumerate(zip(plan.contents, plan.rows, strict=True)):
        c = contents[sha]
        sc = scenes[plan.fold, sha].select(union_index[plan.fold, sha][rows])
        lengths = np.diff(sc.scene_start)
        parts.append(sc)
        file_index.append(np.full(int(lengths.sum()), i, np.int32))
        window_start.append(np.repeat(c.traj.frames[c.windows[rows, 1]], lengths))
        ego_id.append(np.repeat(c.traj.ped_ids[c.windows[rows, 0]], lengths))
    sc = concat_scenes(parts)
    arrays = {
        "scene_start": sc.scene_start,
        "obs": sc.obs,
        "valid": sc.valid,
        "heading": sc.heading,
        "gt_hist": sc.gt_hist,
        "gt_fut": sc.gt_fut,
        "is_ego": sc.is_ego,
        "file_index": np.concatenate(file_index).astype(np.int32),
        "raw_files": np.array(plan.names, dtype=str),
        "window_start": np.concatenate(window_start).astype(np.int64),
        "ego_id": np.concatenate(ego_id).astype(np.int64),
        "agent_id": sc.agent_id,
    }
    assert tuple(arrays) == SPLIT_ARRAYS
    return arrays, sc.own_points


def _tracking_stats(counts: np.ndarray, n_windows: int) -> dict[str, Any]:
    summary = summarize_counts(counts[None, :])
    return {"mota": summary["mota"], "motp": summary["motp"], "idf1": summary["idf1"],
            "id_switches": summary["id_switches"],
            "tracking_gt_points": summary["num_gt_points"], "tracking_eval_windows": n_windows}


def build_params(source: str, params: Any, eval_windows: int = EVAL_WINDOWS,
                 kalman: dict[str, Any] | None = None) -> dict[str, Any]:
    """Return the manifest's ``params``: every builder parameter (``kalman``: the per-fold
    Kalman noise estimates, ``sim`` with ``kalman_noise`` ``"train"``)."""
    out: dict[str, Any] = {
        "obs_len": 8,
        "pred_len": SEQ_LEN - 8,
        "min_agents": 2,
        "balance": {"fraction": balance.FRACTION, "shuffle_seed": balance.SHUFFLE_SEED,
                    "splits": ["train", "val"], "unit": "window", "agents": "egos"},
        "chunk_windows": CHUNK,
    }
    if source == "sim":
        out["assembly"] = {"min_track_points": MIN_TRACK_POINTS, "min_pixels": MIN_PIXELS,
                           "min_visible_frames": MIN_VISIBLE_FRAMES}
        out["tracking_eval"] = {"max_dist": MAX_DIST, "windows_per_split": eval_windows,
                                "ap_iou": IOU_MIN, "amota_dist": AMOTA_DIST,
                                "amota_score_grid": list(TRACK_SCORE_GRID)}
        if kalman:
            from t2fpv_bench.card.kalman_fit import NOISE_IMAGES

            out["kalman_noise"] = {"noise_images_per_split": NOISE_IMAGES,
                                   "estimated_from": "train", "folds": kalman}
    elif source in PERCEIVED_RUNGS:
        out["assembly"] = {"min_pixels": MIN_PIXELS, "min_visible_frames": MIN_VISIBLE_FRAMES}
        if source == "detector":
            out["assembly"]["min_track_points"] = MIN_TRACK_POINTS
    out["perception"] = params.to_dict()
    return out


def build_dataset(raw_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str],
                  source: str = "sim", seed: int = 0, workers: int = 1, progress: bool = True,
                  params: Any = None, overwrite: bool = False,
                  tracking_windows: int = EVAL_WINDOWS) -> Path:
    """Build the frozen dataset from ``raw_dir`` into ``out_dir``; return ``out_dir``.

    ``params`` is a ``PerceptionParams`` (default: the package defaults; for ``bev`` only the
    camera heading model is used).  ``tracking_windows``: windows per fold/split on which the
    tracker is scored (``sim``).  The directory appears complete or not at all: it is written
    as a hidden ``.<name>.partial-*`` sibling, renamed into place when complete and removed on
    failure or Ctrl-C (which also stops every worker at once); one left by a build that was
    killed outright is removed by the next build into the same parent (said on stderr).
    """
    if source not in SOURCES:
        raise DatasetError(f"unknown source {source!r}: expected one of {', '.join(SOURCES)}")
    raw_dir = Path(raw_dir)
    out = Path(out_dir)
    if out.exists() and not overwrite:
        raise DatasetError(f"{out} already exists (choose a new --out or remove it)")
    check_replaceable(out)  # before the perception, not after it
    check_output_dir(out, "dataset directory")
    where = Path(os.path.abspath(out))  # its parent and name, also for ".", "x/.." or "/"
    for stale in clean_stale_partials(where.parent):
        print(f"t2fpv-bench: removed {stale}, the unfinished output of a build that was killed",
              file=sys.stderr)
    params = _default_params(params)
    contents, plans, raw_hashes, raw_values = plan_splits(raw_dir, int(tracking_windows))
    workers = max(1, int(workers))
    noise: dict[str, Any] = {}
    kalman: dict[str, Any] = {}
    if source == "sim":
        from t2fpv_bench.card.kalman_fit import fold_noises

        train = {p.fold: [contents[sha].traj for sha in p.contents] for p in plans
                 if p.split == "train"}
        noise, kalman = fold_noises(train, params, seed, workers, progress)
    units = _units(contents, plans, source, params, seed, noise)
    results = run_pool(_run_unit, units, workers, progress, "build: perceive + assemble", "unit")

    # every fold's scenes of every content, in the order of the windows that fold needs
    scenes: dict[tuple[str, str], Scenes] = {}
    union_index: dict[tuple[str, str], np.ndarray] = {}
    for sha, c in contents.items():
        for fold, needed in c.fold_needed.items():
            scenes[fold, sha] = concat_scenes(
                [r[0] for u, res in zip(units, results, strict=True) if u.content == sha
                 for part, r in zip(u.parts, res, strict=True) if part.fold == fold])
            union_index[fold, sha] = np.cumsum(needed) - 1
    # tracker counts per split: the sum over the groups whose split mask includes it
    split_counts = np.zeros((len(plans), len(COUNT_FIELDS)))
    split_amota = np.zeros((len(plans), len(TRACK_SCORE_GRID), len(COUNT_FIELDS)))
    split_records: list[list[dict[str, Any]]] = [[] for _ in plans]
    for u, res in zip(units, results, strict=True):
        for part, r in zip(u.parts, res, strict=True):
            for sig, cnt, am, rec in zip(part.eval_sigs, r[1], r[2], r[3], strict=True):
                for i in range(len(plans)):
                    if sig >> i & 1:
                        split_counts[i] += cnt
                        split_amota[i] += am
                        split_records[i].append(rec)

    where.parent.mkdir(parents=True, exist_ok=True)
    tmp = where.parent / f".{where.name}.partial-{uuid.uuid4().hex[:12]}"
    tmp.mkdir()
    lock = lock_partial(tmp)
    done = False
    try:
        files: dict[str, str] = {}
        stats: dict[str, dict[str, Any]] = {}
        for i, plan in enumerate(plans):
            arrays, own_points = _split_arrays(plan, contents, scenes, union_index)
            rel = f"{plan.fold}/{plan.split}.npz"
            (tmp / plan.fold).mkdir(exist_ok=True)
            _write_split(tmp / rel, arrays)
            files[rel] = _sha256(tmp / rel)
            card = split_card(arrays)
            if source == "sim":
                card.update(_tracking_stats(split_counts[i], plan.eval_windows))
                card.update(summarize_detections(split_records[i]))
                card["amota"], card["amotp"] = amota_amotp(split_amota[i])
                card.update(split_diagnostics(arrays, [contents[sha].traj
                                                       for sha in plan.contents], own_points))
            stats.setdefault(plan.fold, {})[plan.split] = card
        manifest = {
            "format_version": FORMAT_VERSION,
            "builder_version": BUILDER_VERSION,
            "package_version": __version__,
            "environment": build_environment(),
            "source": source,
            "seed": int(seed),
            "params": build_params(source, params, int(tracking_windows), kalman),
            "raw_files": dict(sorted(raw_hashes.items())),
            "raw_values": dict(sorted(raw_values.items())),
            "files": files,
            "stats": jsonable(stats),
        }
        manifest["content_hash"] = content_hash(manifest)
        text = json.dumps(manifest, indent=2, allow_nan=False) + "\n"
        write_bytes_atomic(tmp / MANIFEST, text.encode("utf-8"))  # a full disk: named
        (tmp / PARTIAL_LOCK).unlink()  # not part of the dataset (the open file keeps the lock)
        if where.exists():
            trash = where.parent / f".{where.name}.old-{uuid.uuid4().hex[:12]}"
            os.replace(where, trash)
            os.replace(tmp, where)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, where)
        done = True
    finally:
        if not done:
            shutil.rmtree(tmp, ignore_errors=True)
        lock.close()
    return out


def check_replaceable(out: str | os.PathLike[str]) -> None:
    """Refuse, before any work, an ``out`` that a build could not put its result in: the
    current directory or one holding it, the root, or (when ``out`` exists: ``--force``) a
    directory that is not a t2fpv-bench dataset.  A dataset directory is a ``manifest.json``
    (a JSON object with ``format_version`` and ``files``) and the files it lists, nothing
    else; anything more (a user's file, a foreign directory) is refused and left untouched."""
    out = Path(out)
    where, cwd = Path(os.path.realpath(out)), Path(os.path.realpath(Path.cwd()))
    if where == where.parent:
        raise DatasetError(f"{out} is the file system's root; expected a new directory")
    if where == cwd or where in cwd.parents:
        raise DatasetError(f"{out} is the current directory or holds it; a build replaces its "
                           "--out as a whole: choose a new directory")
    if not out.exists():
        return
    if out.is_symlink() or not out.is_dir():
        raise DatasetError(f"{out} exists and is not a directory: --force replaces a "
                           "t2fpv-bench dataset directory only")
    files = _dataset_files(out)
    if files is None:
        raise DatasetError(f"{out} is not a t2fpv-bench dataset directory (no readable "
                           f"{MANIFEST} listing its files): --force replaces a dataset "
                           "directory only; left untouched")
    for path in sorted(out.rglob("*")):
        rel = path.relative_to(out).as_posix()
        if rel not in files and not (path.is_dir() and not path.is_symlink()
                                     and any(f.startswith(f"{rel}/") for f in files)):
            raise DatasetError(f"{out} holds {rel}, which is not part of its t2fpv-bench "
                               "dataset: --force replaces a dataset directory only; left "
                               "untouched (move that file away or choose a new --out)")


def _dataset_files(root: Path) -> set[str] | None:
    """The relative paths of a dataset directory's own files (its manifest and the files the
    manifest lists), or None when ``root`` holds no readable dataset manifest."""
    from t2fpv_bench.jsonio import read_json

    try:
        manifest = read_json(root / MANIFEST)
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or "format_version" not in manifest \
            or not isinstance(manifest.get("files"), dict):
        return None
    return {MANIFEST, *map(str, manifest["files"])}


def _write_split(path: Path, arrays: dict[str, np.ndarray]) -> None:
    write_npz(path, arrays)


def _sha256(path: Path) -> str:
    from t2fpv_bench.raw import sha256_file

    return sha256_file(path)
