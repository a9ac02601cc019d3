"""Reproducible training state: seeding, RNG snapshots, atomic checkpoint files.

A checkpoint holds only tensors and plain Python values, so it loads with
``torch.load(weights_only=True)`` (no pickled objects are ever executed).
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from t2fpv_bench.atomic import atomic_path
from t2fpv_bench.errors import BenchError, OutputError

#: Version of the checkpoint layout; a mismatch means "start this stage again".
CHECKPOINT_VERSION = 1


class CheckpointError(BenchError):
    """A checkpoint file cannot be read or belongs to a different run."""


def configure_torch(threads: int) -> None:
    """Fix the intra-op thread count and ask torch for deterministic algorithms."""
    torch.set_num_threads(int(threads))
    torch.use_deterministic_algorithms(True, warn_only=True)


def seed_everything(seed: int) -> None:
    """Seed Python's, numpy's and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def capture_rng() -> dict[str, Any]:
    """Snapshot the global RNG states (Python, numpy, torch) as tensors and plain values."""
    py_version, py_state, py_gauss = random.getstate()
    np_name, np_keys, np_pos, np_has_gauss, np_gauss = np.random.get_state()
    return {
        "python": {"version": py_version, "state": list(py_state), "gauss": py_gauss},
        "numpy": {
            "name": np_name,
            "keys": torch.from_numpy(np.asarray(np_keys, dtype=np.int64)),
            "pos": int(np_pos),
            "has_gauss": int(np_has_gauss),
            "gauss": float(np_gauss),
        },
        "torch": torch.get_rng_state(),
    }


def restore_rng(state: dict[str, Any]) -> None:
    """Restore the global RNG states captured by :func:`capture_rng`."""
    py = state["python"]
    random.setstate((py["version"], tuple(py["state"]), py["gauss"]))
    n = state["numpy"]
    keys = n["keys"].numpy().astype(np.uint32)
    np.random.set_state((n["name"], keys, n["pos"], n["has_gauss"], n["gauss"]))
    torch.set_rng_state(state["torch"])


def save_atomic(obj: dict[str, Any], path: Path) -> None:
    """Write ``obj`` with ``torch.save`` to a temporary sibling, then rename it into place.
    A failed write (disk full) raises one :class:`~t2fpv_bench.errors.OutputError` naming
    ``path`` and the reason; nothing is left of the temporary file."""
    try:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            torch.save(obj, fh)
            fh.flush()
            os.fsync(fh.fileno())
    except RuntimeError as exc:  # torch's zip writer, failing after the OS error of a write
        cause = _os_error_behind(exc)
        if cause is None:
            raise
        raise OutputError(f"cannot write {path}: {cause.strerror or cause}") from None


def _os_error_behind(exc: BaseException) -> OSError | None:
    """The OS error ``exc`` was raised from or while handling, if any."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, OSError):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_atomic` (tensors and plain values only)."""
    try:
        obj = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt or foreign file
        raise CheckpointError(
            f"{path}: cannot read checkpoint ({type(exc).__name__}: {exc}); "
            "remove it to restart this stage"
        ) from None
    if not isinstance(obj, dict) or obj.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: not a t2fpv-bench checkpoint of version {CHECKPOINT_VERSION}; "
            "remove it to restart this stage"
        )
    return obj


def clone_state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """Return a detached copy of a module's state dict."""
    return {k: v.detach().clone() for k, v in module.state_dict().items()}
