"""Provenance of a result: the code (version, git commit) and the environment it ran in."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path
from typing import Any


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


def environment(threads: int, device: str = "cpu") -> dict[str, Any]:
    """Python, torch and numpy versions, thread count, device, platform."""
    import numpy
    import torch

    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "threads": int(threads),
        "deterministic_algorithms": bool(torch.are_deterministic_algorithms_enabled()),
        "device": device,
        "device_name": _device_name(device),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def _device_name(device: str) -> str:
    import torch

    if device == "cuda" and torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    return platform.processor() or platform.machine()
