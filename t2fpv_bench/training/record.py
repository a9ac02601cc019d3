"""Result records: provenance (code, environment) and atomic JSON files."""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from t2fpv_bench.atomic import write_bytes_atomic

#: Version of the result-record layout (``result.json``).
SCHEMA_VERSION = 1


def code_version() -> dict[str, Any]:
    """Package version, git commit and dirty flag of the installed code (None outside git)."""
    from t2fpv_bench import __version__

    here = Path(__file__).resolve().parent
    commit: str | None = None
    dirty: bool | None = None
    try:
        top = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"], cwd=here, capture_output=True, text=True,
            timeout=10, check=True,
        ).stdout.strip()
        if top and (Path(top) / "t2fpv_bench").resolve() == here.parent:
            commit = subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=top, capture_output=True, text=True,
                timeout=10, check=True,
            ).stdout.strip() or None
            status = subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"], cwd=top,
                capture_output=True, text=True, timeout=10, check=True,
            ).stdout
            dirty = bool(status.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    return {"package_version": __version__, "git_commit": commit, "git_dirty": dirty}


def environment(threads: int) -> dict[str, Any]:
    """Python, torch and numpy versions, thread count, platform."""
    import numpy
    import torch

    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "threads": int(threads),
        "deterministic_algorithms": bool(torch.are_deterministic_algorithms_enabled()),
        "device": "cpu",
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays and non-finite floats into strict JSON values."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json_atomic(obj: Any, path: Path) -> None:
    """Write ``obj`` as indented JSON to a temporary sibling, then rename it into place."""
    text = json.dumps(jsonable(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"
    write_bytes_atomic(path, text.encode("utf-8"))


def read_json(path: Path) -> Any:
    """Read a JSON file."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)
