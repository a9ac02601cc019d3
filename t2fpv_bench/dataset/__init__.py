"""The frozen FPV dataset: open (verifying every hash), splits, batches, stable agent keys.

Usage::

    ds = Dataset.open(path)
    sd = ds.split("eth", "test")
    batch = sd.scene_batch()        # SceneBatch: observed history only
    train = sd.training_batch()     # TrainingBatch: + gt_hist, gt_fut
    keys = sd.agent_keys()          # raw_file, window_start, ego_id, agent_id per agent
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from t2fpv_bench.batch import SceneBatch, TrainingBatch, scene_rows
from t2fpv_bench.dataset.format import (
    AGENT_ARRAYS,
    MANIFEST,
    READ_FORMAT_VERSIONS,
    REQUIRED_FIELDS,
    SPLIT_SPEC,
    content_hash,
)
from t2fpv_bench.dataset.npzio import read_npz
from t2fpv_bench.errors import DatasetError
from t2fpv_bench.jsonio import JSONBoundError, read_json
from t2fpv_bench.raw import FOLDS, SPLITS, sha256_file

__all__ = ["Dataset", "SplitData", "read_manifest", "verify_dataset"]


def read_manifest(root: Path) -> dict[str, Any]:
    """Read and check a dataset's manifest.json (not the files it lists)."""
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset directory not found")
    path = root / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{path}: missing (not a complete t2fpv-bench dataset directory)")
    try:
        manifest = read_json(path)
    except JSONBoundError as exc:  # bounded before parsing: the parser recurses
        raise DatasetError(f"{path}: {exc}") from None
    except ValueError as exc:  # UnicodeDecodeError, JSONDecodeError
        raise DatasetError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    version = manifest.get("format_version")
    if version not in READ_FORMAT_VERSIONS:
        raise DatasetError(
            f"{path}: format_version {version!r} is not supported "
            f"(expected one of {', '.join(map(str, READ_FORMAT_VERSIONS))})"
        )
    for key in REQUIRED_FIELDS[version]:
        if key not in manifest:
            raise DatasetError(f"{path}: missing field {key!r}")
    if version == 1 and "raw_values" in manifest:
        raise DatasetError(f"{path}: format_version 1 with a format-2 field 'raw_values' "
                           "(edited manifest?)")
    files = manifest["files"]
    if not isinstance(files, dict):
        raise DatasetError(f"{path}: field 'files' must map file names to sha256")
    try:
        expected = content_hash(manifest)
    except ValueError:
        expected = None
    if expected != manifest["content_hash"]:
        covered = ("the listed file hashes" if version == 1 else
                   "the manifest's data fields (files, source, seed, params, raw_values, "
                   "stats, ...)")
        raise DatasetError(f"{path}: content_hash does not match {covered}; the manifest "
                           "or the files were edited")
    return manifest


def verify_dataset(path: str | os.PathLike[str]) -> list[str]:
    """Check every file of a dataset against its manifest; return one problem line per file
    (empty when everything matches)."""
    root = Path(path)
    manifest = read_manifest(root)
    problems = []
    for rel, expected in manifest["files"].items():
        f = root / rel
        if not f.is_file():
            problems.append(f"{f}: missing (listed in {MANIFEST})")
        elif sha256_file(f) != expected:
            problems.append(f"{f}: sha256 mismatch (corrupted or modified; expected {expected})")
    expected_files = {f"{fold}/{split}.npz" for fold in FOLDS for split in SPLITS}
    for rel in sorted(expected_files - set(manifest["files"])):
        problems.append(f"{root / rel}: not listed in {MANIFEST}")
    return problems


class SplitData:
    """One fold/split of a dataset: its arrays and batches."""

    def __init__(self, fold: str, split: str, arrays: dict[str, np.ndarray]):
        self.fold = fold
        self.split = split
        self.arrays = arrays

    @property
    def num_scenes(self) -> int:
        """Number of scenes (egos)."""
        return int(len(self.arrays["scene_start"]) - 1)

    @property
    def num_agents(self) -> int:
        """Number of agent rows (egos + detections)."""
        return int(self.arrays["obs"].shape[0])

    def _rows(self, scenes: Any) -> tuple[np.ndarray, np.ndarray]:
        start = self.arrays["scene_start"]
        if scenes is None:
            return np.arange(self.num_agents), start
        scenes = np.asarray(scenes, dtype=np.int64).reshape(-1)
        if scenes.size and (scenes.min() < 0 or scenes.max() >= self.num_scenes):
            raise IndexError(f"scene index out of range 0..{self.num_scenes - 1}")
        return scene_rows(start, scenes)

    def scene_batch(self, scenes: Any = None) -> SceneBatch:
        """Return the inference batch (no ground truth) of the given scenes (default: all)."""
        rows, start = self._rows(scenes)
        a = self.arrays
        return SceneBatch(obs=a["obs"][rows], valid=a["valid"][rows], heading=a["heading"][rows],
                          is_ego=a["is_ego"][rows], scene_start=start)

    def training_batch(self, scenes: Any = None) -> TrainingBatch:
        """Return the training batch (with gt_hist and gt_fut) of the given scenes."""
        rows, start = self._rows(scenes)
        a = self.arrays
        return TrainingBatch(obs=a["obs"][rows], valid=a["valid"][rows],
                             heading=a["heading"][rows], is_ego=a["is_ego"][rows],
                             scene_start=start, gt_hist=a["gt_hist"][rows],
                             gt_fut=a["gt_fut"][rows])

    def subset(self, scenes: Any) -> SplitData:
        """The split restricted to the given scenes, in the given order: every per-agent array
        keeps their rows, ``scene_start`` is rebuilt, the others (``raw_files``) are kept."""
        rows, start = self._rows(scenes)
        n = self.num_agents
        arrays = {k: v[rows] if k not in ("scene_start", "raw_files") and np.shape(v)[:1] == (n,)
                  else v for k, v in self.arrays.items()}
        arrays["scene_start"] = start
        return SplitData(self.fold, self.split, arrays)

    def agent_keys(self) -> dict[str, np.ndarray]:
        """Return the stable key of every agent: raw_file (<U), window_start, ego_id, agent_id."""
        a = self.arrays
        return {
            "raw_file": a["raw_files"][a["file_index"]],
            "window_start": a["window_start"],
            "ego_id": a["ego_id"],
            "agent_id": a["agent_id"],
        }


class Dataset:
    """A frozen dataset directory whose files were all checked against the manifest."""

    def __init__(self, root: Path, manifest: dict[str, Any]):
        self.root = root
        self.manifest = manifest
        self._splits: dict[tuple[str, str], SplitData] = {}

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Dataset:
        """Open a dataset, verifying every file's sha256 (DatasetError naming the file)."""
        root = Path(path)
        problems = verify_dataset(root)
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise DatasetError(problems[0] + more)
        return cls(root, read_manifest(root))

    @property
    def content_hash(self) -> str:
        """The dataset's identity."""
        return str(self.manifest["content_hash"])

    @property
    def builder_version(self) -> int:
        """The builder version that made the dataset (1 for datasets that recorded the package
        version, as builder 1 did)."""
        value = self.manifest.get("builder_version")
        return value if isinstance(value, int) else 1

    @property
    def source(self) -> str:
        """The perception source (``sim``, ``bev`` or an ablation rung, ``fov``, ``occlusion``,
        ``detector``)."""
        return str(self.manifest["source"])

    @property
    def stats(self) -> dict[str, Any]:
        """The statistics recorded at build time."""
        return dict(self.manifest.get("stats", {}))

    def split(self, fold: str, split: str) -> SplitData:
        """Return one fold/split (loaded on first use)."""
        if fold not in FOLDS or split not in SPLITS:
            raise DatasetError(
                f"unknown fold/split {fold}/{split}: expected fold in {', '.join(FOLDS)} and "
                f"split in {', '.join(SPLITS)}"
            )
        key = (fold, split)
        if key not in self._splits:
            rel = f"{fold}/{split}.npz"
            path = self.root / rel
            try:
                arrays = read_npz(path, layout=SPLIT_SPEC)
            except (OSError, ValueError) as exc:
                raise DatasetError(f"{path}: cannot read ({exc})") from None
            _check_arrays(path, arrays)
            self._splits[key] = SplitData(fold, split, arrays)
        return self._splits[key]


def _check_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    for name, (dtype, tail) in SPLIT_SPEC.items():
        if name not in arrays:
            raise DatasetError(f"{path}: array {name!r} missing")
        arr = arrays[name]
        ok = arr.dtype.kind == "U" if dtype == "str" else arr.dtype == np.dtype(dtype)
        if not ok or arr.shape[1:] != tail:
            raise DatasetError(
                f"{path}: array {name!r} is {arr.dtype}{list(arr.shape)}, expected {dtype} "
                f"[N{''.join(f', {d}' for d in tail)}]"
            )
    n = arrays["obs"].shape[0]
    for name in AGENT_ARRAYS:
        if arrays[name].shape[0] != n:
            raise DatasetError(f"{path}: array {name!r} has {arrays[name].shape[0]} rows, "
                               f"expected {n}")
    start = arrays["scene_start"]
    if start.size == 0 or start[0] != 0 or start[-1] != n or (np.diff(start) < 1).any():
        raise DatasetError(f"{path}: scene_start is not increasing row offsets from 0 to {n}")
