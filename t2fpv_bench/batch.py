"""Explicit batch types handed to plugins.

A batch is a set of whole scenes stacked along the agent axis.  Scene ``s`` owns rows
``scene_start[s]:scene_start[s + 1]``; its first row is the ego.  Arrays are numpy arrays or,
after :meth:`SceneBatch.to_torch`, torch tensors (same names, same shapes).

* :class:`SceneBatch` is what a plugin sees at inference: the observed history only.  Asking it
  for a ground-truth field raises :class:`GroundTruthUnavailable`, so an oracle leak cannot
  happen by accident.
* :class:`TrainingBatch` adds the ground-truth history and future; plugins get it only inside
  the harness's training loop.

Shapes (A agents, S scenes, ``OBS_LEN`` = 8, ``PRED_LEN`` = 12):

============  ==============  =========================================================
field         shape           meaning
============  ==============  =========================================================
obs           [A, 8, 2]       observed history in world metres, NaN where missing
valid         [A, 8]          True where the tracker produced the point
heading       [A, 8]          heading in radians (world frame), NaN where missing
is_ego        [A]             True for the first row of each scene
scene_start   [S + 1]         row offsets of the scenes
gt_hist       [A, 8, 2]       ground-truth history (TrainingBatch only)
gt_fut        [A, 12, 2]      ground-truth future (TrainingBatch only)
============  ==============  =========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from t2fpv_bench.arrays import is_tensor, to_numpy
from t2fpv_bench.constants import OBS_LEN as OBS_LEN  # re-exported
from t2fpv_bench.constants import PRED_LEN as PRED_LEN  # re-exported

GT_FIELDS = ("gt_hist", "gt_fut")


class GroundTruthUnavailable(AttributeError):
    """Raised when inference code asks a :class:`SceneBatch` for ground truth."""


@dataclass(frozen=True, eq=False)
class SceneBatch:
    """Inference-time batch: observed histories of whole scenes, no ground truth."""

    obs: Any
    valid: Any
    heading: Any
    is_ego: Any
    scene_start: Any

    def __getattr__(self, name: str) -> Any:
        if name in GT_FIELDS:
            raise GroundTruthUnavailable(
                f"{name} is ground truth and is not available at inference "
                "(plugins get it only in TrainingBatch, inside the training loop)"
            )
        raise AttributeError(name)

    @property
    def num_agents(self) -> int:
        """Number of agent rows."""
        return int(self.obs.shape[0])

    @property
    def num_scenes(self) -> int:
        """Number of scenes."""
        return int(len(self.scene_start) - 1)

    @property
    def scene_index(self) -> Any:
        """Scene number of every row, [A] int64."""
        start = np.asarray(to_numpy(self.scene_start))
        idx = np.repeat(np.arange(len(start) - 1), np.diff(start))
        if is_tensor(self.obs):
            import torch

            return torch.as_tensor(idx, device=self.obs.device)
        return idx

    def inference(self) -> SceneBatch:
        """Return the inference view of this batch (drops any ground truth)."""
        return SceneBatch(self.obs, self.valid, self.heading, self.is_ego, self.scene_start)

    def to_torch(self, device: Any = None, dtype: Any = None) -> SceneBatch:
        """Return the same batch with torch tensors (floats as ``dtype``, default float32)."""
        import torch

        dtype = dtype or torch.float32
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            t = torch.as_tensor(np.asarray(value) if not is_tensor(value) else value)
            if t.is_floating_point():
                t = t.to(dtype)
            out[f.name] = t.to(device) if device is not None else t
        return replace(self, **out)

    def to_numpy(self) -> SceneBatch:
        """Return the same batch with numpy arrays."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is not None:
                out[f.name] = to_numpy(value)
        return replace(self, **out)

    def select_scenes(self, scenes: Any) -> SceneBatch:
        """Return the batch of the given scene numbers, in that order."""
        scenes = np.asarray(to_numpy(scenes), dtype=np.int64).reshape(-1)
        start = np.asarray(to_numpy(self.scene_start), dtype=np.int64)
        if scenes.size and (scenes.min() < 0 or scenes.max() >= len(start) - 1):
            raise IndexError(f"scene numbers must lie in [0, {len(start) - 1}), got {scenes}")
        rows, new_start = scene_rows(start, scenes)
        out = {}
        for f in fields(self):
            arr = getattr(self, f.name)
            if f.name == "scene_start":
                value: Any = new_start
                if is_tensor(self.obs):
                    import torch

                    value = torch.as_tensor(new_start, device=self.obs.device)
                out[f.name] = value
            elif arr is not None:
                out[f.name] = arr[rows] if not is_tensor(arr) else arr[_torch_index(rows, arr)]
        return replace(self, **out)


@dataclass(frozen=True, eq=False)
class TrainingBatch(SceneBatch):
    """Training-time batch: a :class:`SceneBatch` plus the ground-truth history and future."""

    gt_hist: Any = None
    gt_fut: Any = None

    def __getattr__(self, name: str) -> Any:
        raise AttributeError(name)


def scene_rows(scene_start: Any, scenes: Any) -> tuple[np.ndarray, np.ndarray]:
    """Return the rows of ``scenes`` (in that order) under offsets ``scene_start``, and the
    offsets of the selection."""
    start = np.asarray(scene_start, dtype=np.int64)
    scenes = np.asarray(scenes, dtype=np.int64).reshape(-1)
    lengths = start[scenes + 1] - start[scenes]
    new_start = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    # row r of the selection is old row start[scene] + (r - new_start[scene position])
    rows = np.repeat(start[scenes] - new_start[:-1], lengths) + np.arange(new_start[-1])
    return rows, new_start


def _torch_index(rows: np.ndarray, like: Any) -> Any:
    import torch

    return torch.as_tensor(rows, device=like.device)
