"""The default dataset cache: the ``sim`` dataset of a raw data directory, built once.

Its key covers the raw files' parsed values (their canonical hash: line endings or spacing do not
matter, as they do not change the dataset), the source, the seed, the builder version and every
builder parameter, so a change of any of them builds a new dataset instead of reusing a stale one.
The dataset lives under ``cache_root()/datasets/<key>`` and is verified by hash when opened.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

#: Typical wall time of a full default build on 2 cores, for the user notice.
TYPICAL_BUILD = "a few minutes with --workers 2 (273 s measured on 2 cores)"


def default_dataset_key(raw_dir: Path, source: str = "sim", seed: int = 0) -> str:
    """Cache key of the default dataset built from ``raw_dir``."""
    from t2fpv_bench.dataset.build import build_params
    from t2fpv_bench.dataset.format import BUILDER_VERSION
    from t2fpv_bench.perception.identity import raw_values
    from t2fpv_bench.perception.params import PerceptionParams

    blob = json.dumps({"raw_values": raw_values(raw_dir), "source": source, "seed": seed,
                       "builder_version": BUILDER_VERSION,
                       "params": build_params(source, PerceptionParams())}, sort_keys=True)
    return f"{source}-{hashlib.sha256(blob.encode()).hexdigest()[:16]}"


def default_dataset_path(raw: Path | None = None) -> Path:
    """Where the default ``sim`` dataset of the raw data (``--raw``, else the default raw
    directory) lives in the cache."""
    from t2fpv_bench.raw import cache_root, resolve_raw_dir

    return cache_root() / "datasets" / default_dataset_key(resolve_raw_dir(raw))


def open_dataset(dataset: Path | None, raw: Path | None = None, workers: int = 1,
                 progress: bool = True) -> Any:
    """Open ``dataset``, or build (first time) or reuse the default ``sim`` dataset of the raw
    data; with ``progress`` a line on stderr says which, and where."""
    from t2fpv_bench.dataset import Dataset

    if dataset is not None:
        return Dataset.open(Path(dataset))
    from t2fpv_bench.raw import resolve_raw_dir

    raw_dir = resolve_raw_dir(raw)
    path = default_dataset_path(raw_dir)
    if not (path / "manifest.json").exists():
        from t2fpv_bench.dataset.build import build_dataset

        if progress:
            print(f"building the default sim dataset from {raw_dir} into {path} "
                  f"(once; {TYPICAL_BUILD}); pass --dataset DIR to use another",
                  file=sys.stderr)
        build_dataset(raw_dir, path, source="sim", seed=0, workers=workers, progress=progress)
    elif progress:
        print(f"using the default sim dataset {path}", file=sys.stderr)
    return Dataset.open(path)
