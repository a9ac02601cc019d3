"""The frozen dataset format (docs/dataset-format.md): names, dtypes, the content hash."""

from __future__ import annotations

import hashlib
import json

FORMAT_VERSION = 1
MANIFEST = "manifest.json"

#: Arrays of every split file, in file order, with their dtype kind and trailing shape.
SPLIT_SPEC: dict[str, tuple[str, tuple[int, ...]]] = {
    "scene_start": ("int64", ()),
    "obs": ("float32", (8, 2)),
    "valid": ("bool", (8,)),
    "heading": ("float32", (8,)),
    "gt_hist": ("float32", (8, 2)),
    "gt_fut": ("float32", (12, 2)),
    "is_ego": ("bool", ()),
    "file_index": ("int32", ()),
    "raw_files": ("str", ()),
    "window_start": ("int64", ()),
    "ego_id": ("int64", ()),
    "agent_id": ("int64", ()),
}
SPLIT_ARRAYS: tuple[str, ...] = tuple(SPLIT_SPEC)
#: Arrays with one row per agent.
AGENT_ARRAYS: tuple[str, ...] = ("obs", "valid", "heading", "gt_hist", "gt_fut", "is_ego",
                                 "file_index", "window_start", "ego_id", "agent_id")


def canonical_hash(files: dict[str, str]) -> str:
    """Return the sha256 of the canonical JSON (sorted keys, no spaces) of ``files``."""
    text = json.dumps(files, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
