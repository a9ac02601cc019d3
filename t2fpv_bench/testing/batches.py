"""Synthetic batches shaped like the frozen dataset, for plugin tests and the kit."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields as dataclass_fields

import numpy as np

from t2fpv_bench.arrays import to_numpy as _np
from t2fpv_bench.batch import SceneBatch, TrainingBatch, scene_rows
from t2fpv_bench.constants import OBS_LEN, PRED_LEN, STEP_SECONDS
from t2fpv_bench.interp import fill_linear

#: Gaussian position noise of a detection row (m per axis), unless told otherwise.
DET_NOISE_M = 0.15


def make_batch(
    num_scenes: int = 4,
    agents_per_scene: int | tuple[int, int] = 4,
    missing_rate: float = 0.3,
    seed: int = 0,
    *,
    training: bool = False,
    min_valid: int = 3,
    dt: float = STEP_SECONDS,
    det_noise: float = DET_NOISE_M,
) -> SceneBatch | TrainingBatch:
    """Return a synthetic batch of walking pedestrians shaped like the frozen dataset.

    Each scene has ``agents_per_scene`` agents (an int, or an inclusive ``(low, high)`` range
    drawn per scene); row 0 is the ego, with a complete, noise-free history.  Agents walk at
    about 1.3 m/s (some stand) with slowly turning headings, sampled every ``dt`` seconds,
    around scene centres 8-16 m from the origin.  Detection rows get Gaussian position noise
    (``det_noise`` m) and lose each observed point with probability ``missing_rate``, but keep
    at least ``min_valid`` points (``missing_rate=1`` leaves exactly ``min_valid``).  Arrays are
    float32 / bool / int64 as in the dataset; ``training=True`` returns a
    :class:`TrainingBatch` with the ground-truth history and future.
    """
    if num_scenes < 1:
        raise ValueError("num_scenes must be >= 1")
    if not 0.0 <= missing_rate <= 1.0:
        raise ValueError("missing_rate must lie in [0, 1]")
    if not 1 <= min_valid <= OBS_LEN:
        raise ValueError(f"min_valid must lie in [1, {OBS_LEN}]")
    rng = np.random.default_rng(seed)
    if isinstance(agents_per_scene, tuple):
        low, high = agents_per_scene
        sizes = rng.integers(low, high + 1, num_scenes)
    else:
        sizes = np.full(num_scenes, agents_per_scene)
    if sizes.min() < 1:
        raise ValueError("every scene needs at least its ego")
    return _scenes(rng, sizes, missing_rate, min_valid, dt, det_noise, training)


def replace_scenes(
    batch: SceneBatch,
    keep: Sequence[int] | np.ndarray,
    seed: int,
    missing_rate: float = 0.3,
    *,
    min_valid: int = 3,
) -> SceneBatch | TrainingBatch:
    """Return a numpy batch with the layout of ``batch`` (the same scenes, each with the same
    number of agents, in the same rows) in which the scenes ``keep`` are unchanged and every
    other scene is a new synthetic scene (as :func:`make_batch` draws them, with ``seed``).

    A plugin that treats scenes independently gives the scenes ``keep`` exactly the same
    output in both batches.  A :class:`TrainingBatch` gives a :class:`TrainingBatch`.
    """
    b = batch.to_numpy()
    start = np.asarray(b.scene_start, dtype=np.int64)
    training = isinstance(b, TrainingBatch)
    donor = _scenes(np.random.default_rng(seed), np.diff(start), missing_rate, min_valid,
                    STEP_SECONDS, DET_NOISE_M, training)
    kept = np.zeros(b.num_agents, dtype=bool)
    kept[scene_rows(start, np.asarray(keep, dtype=np.int64))[0]] = True
    names = ("obs", "valid", "heading", *(("gt_hist", "gt_fut") if training else ()))
    fields = {f.name: getattr(b, f.name) for f in dataclass_fields(b)}
    for name in names:
        mine, theirs = np.asarray(fields[name]), np.asarray(getattr(donor, name))
        mask = kept.reshape((-1,) + (1,) * (mine.ndim - 1))
        fields[name] = np.where(mask, mine, theirs)
    return type(b)(**fields)


def _scenes(rng: np.random.Generator, sizes: np.ndarray, missing_rate: float, min_valid: int,
            dt: float, det_noise: float, training: bool) -> SceneBatch | TrainingBatch:
    """Synthetic scenes of the given sizes, drawn from ``rng`` (see :func:`make_batch`)."""
    num_scenes = len(sizes)
    scene_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    a = int(scene_start[-1])
    steps = OBS_LEN + PRED_LEN
    is_ego = np.zeros(a, dtype=bool)
    is_ego[scene_start[:-1]] = True
    scene_of = np.repeat(np.arange(num_scenes), sizes)

    centre = rng.uniform(8.0, 16.0, (num_scenes, 2))
    start = centre[scene_of] + rng.uniform(-5.0, 5.0, (a, 2))
    speed = np.clip(rng.normal(1.3, 0.25, a), 0.4, 2.2)
    speed = np.where(rng.random(a) < 0.1, rng.uniform(0.0, 0.1, a), speed)  # some stand
    turn = rng.normal(0.0, 0.06, a)[:, None] + rng.normal(0.0, 0.04, (a, steps))
    heading = rng.uniform(-np.pi, np.pi, a)[:, None] + np.cumsum(turn, axis=1)
    step = (speed * dt)[:, None, None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    pos = start[:, None, :] + np.cumsum(step, axis=1) - step[:, :1]
    gt_hist, gt_fut = pos[:, :OBS_LEN], pos[:, OBS_LEN:]

    noise = rng.normal(0.0, det_noise, (a, OBS_LEN, 2)) * (~is_ego)[:, None, None]
    valid = rng.random((a, OBS_LEN)) >= missing_rate
    keep = np.argsort(rng.random((a, OBS_LEN)), axis=1)[:, :min_valid]
    np.put_along_axis(valid, keep, True, axis=1)
    valid[is_ego] = True
    obs = np.where(valid[..., None], gt_hist + noise, np.nan)
    head_noise = rng.normal(0.0, 0.1, (a, OBS_LEN)) * ~is_ego[:, None]
    obs_heading = np.where(valid, heading[:, :OBS_LEN] + head_noise, np.nan)
    obs_heading = (obs_heading + np.pi) % (2 * np.pi) - np.pi

    fields = dict(
        obs=obs.astype(np.float32),
        valid=valid,
        heading=obs_heading.astype(np.float32),
        is_ego=is_ego,
        scene_start=scene_start,
    )
    if training:
        return TrainingBatch(
            **fields, gt_hist=gt_hist.astype(np.float32), gt_fut=gt_fut.astype(np.float32)
        )
    return SceneBatch(**fields)


def filled_history(batch: SceneBatch) -> np.ndarray:
    """Return the linearly filled history [A, 8, 2] float32 of a numpy batch (corrector input)."""
    return fill_linear(_np(batch.obs), _np(batch.valid)).astype(np.float32)
