"""The frozen dataset format (docs/dataset-format.md): names, dtypes, the content hash."""

from __future__ import annotations

import hashlib
import json
from typing import Any

#: Format version written by this builder (2: the content hash covers the whole data
#: description, see :func:`content_hash`).
FORMAT_VERSION = 2
#: Format versions the reader accepts (1: the content hash covers ``files`` only).
READ_FORMAT_VERSIONS = (1, 2)
#: Version of the builder's algorithm (perception and assembly); a change of it changes the
#: data.  Builder 1 recorded the package version ("0.1.0") instead; 2: perception v2 (scored
#: detector, body heights); 3: the tracker's Kalman noise estimated per fold from its train split;
#: 4: less depth noise by default (``depth_pair_sigma`` 0.05, ``depth_jitter_rel`` 0.04, was 0.10
#: and 0.07; docs/perception-history.md, "Builder 4").
BUILDER_VERSION = 4
MANIFEST = "manifest.json"
#: The manifest's ``source`` values in ablation-ladder order, each rung adding one perception
#: error to the one before (:mod:`t2fpv_bench.dataset.ladder`); ``sim`` is the default dataset.
LADDER = ("bev", "fov", "occlusion", "detector", "sim")
#: What each rung adds to the rung before it.
RUNG_ADDS = {
    "bev": "nothing (top-down, perfect histories)",
    "fov": "field of view (GT points where in view, perfect identity)",
    "occlusion": "occlusion by other bodies (GT points where visible)",
    "detector": "detector noise and misses (identity still known, no tracker)",
    "sim": "tracking (identity switches, fragments): the full FPV simulation",
}
#: Manifest fields that do not describe the data, so the format-2 content hash leaves them out:
#: the hash itself, the byte sha256 of the raw files (line endings and spacing; their parsed
#: values are in ``raw_values``), the package version that ran the builder, and the versions of
#: the numerical libraries it ran with (``environment``: the same data built elsewhere keeps its
#: hash; data that differ with the libraries differ in ``files``).
UNHASHED_FIELDS = ("content_hash", "raw_files", "package_version", "environment")
#: The distributions whose versions a build records in the manifest's ``environment``: the
#: numerical libraries the builder's output depends on.
BUILD_LIBRARIES = ("numpy", "scipy", "trimesh", "filterpy", "motmetrics", "pandas")


def build_environment() -> dict[str, str]:
    """The manifest's ``environment``: the Python version and the installed version of each of
    :data:`BUILD_LIBRARIES` (``"not installed"`` where one is missing)."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in BUILD_LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
#: Fields every manifest of a format has.
REQUIRED_FIELDS: dict[int, tuple[str, ...]] = {
    1: ("format_version", "source", "files", "content_hash"),
    2: ("format_version", "builder_version", "source", "seed", "params", "raw_files",
        "raw_values", "files", "content_hash", "stats"),
}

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


def canonical_hash(files: dict[str, Any]) -> str:
    """Return the sha256 of the canonical JSON (sorted keys, no spaces) of ``files``."""
    text = json.dumps(files, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def content_hash(manifest: dict[str, Any]) -> str:
    """Return the content hash a manifest must carry, by its ``format_version``.

    Format 1: the canonical hash of ``files``.  Format 2: the canonical hash of every field
    except :data:`UNHASHED_FIELDS` (so ``source``, ``seed``, ``params``, ``raw_values``,
    ``files``, ``stats`` and any other field describing the data are covered).
    """
    if manifest.get("format_version") == 1:
        return canonical_hash(manifest["files"])
    return canonical_hash({k: v for k, v in manifest.items() if k not in UNHASHED_FIELDS})
