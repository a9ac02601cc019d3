"""Speed of the FPV perception: one instance-segmentation render and the whole window pipeline.

Targets: one 640x480 render with 30 pedestrians in view in under 2 ms (median); perceiving a
synthetic crowd of 60 walkers (all their windows) at >= 500 windows per second.
Run: ``python -m pytest benchmarks/bench_render.py --benchmark-only``.
"""

from __future__ import annotations

import cv2
import numpy as np

from t2fpv_bench.perception import PerceptionParams, perceive_windows
from t2fpv_bench.perception.render import render_view
from t2fpv_bench.raw import RawTrajectories

RENDER_LIMIT_S = 0.002
MIN_WINDOWS_PER_S = 500.0


def crowd_in_view(n: int = 30, seed: int = 0) -> np.ndarray:
    """``n`` pedestrian positions spread over the camera's view, 1.5 .. 20 m ahead."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1.5, 20.0, n)
    bearing = rng.uniform(-0.6, 0.6, n)  # inside the 83 deg horizontal FOV
    return np.stack([depth * np.cos(bearing), depth * np.sin(bearing)], axis=1)


def test_render_30_in_view(benchmark) -> None:
    cv2.setNumThreads(1)
    params = PerceptionParams()
    others = crowd_in_view()
    result = benchmark(render_view, np.zeros(2), 0.0, others, params)
    assert (result.visible > 0).sum() >= 10  # a real crowd: many bodies drawn, some occluded
    assert benchmark.stats.stats.median < RENDER_LIMIT_S


def synthetic_crowd(n_peds: int = 60, n_frames: int = 60, seed: int = 0) -> RawTrajectories:
    """Walkers crossing a 20 x 20 m square at 1.3 m/s, all present in every frame."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(0.0, 20.0, (n_peds, 2))
    angle = rng.uniform(-np.pi, np.pi, n_peds)
    vel = 1.3 * 0.4 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    t = np.arange(n_frames)[:, None, None]
    xy = start[None] + t * vel[None]
    return RawTrajectories("synthetic.txt", "0" * 64, np.arange(n_frames) * 10,
                           np.arange(1, n_peds + 1), xy)


def test_perceive_windows_throughput(benchmark) -> None:
    cv2.setNumThreads(1)
    traj = synthetic_crowd()
    n_frames, n_peds = traj.present.shape
    starts = np.arange(n_frames - 19)
    ego, st = np.meshgrid(np.arange(n_peds), starts)
    windows = np.stack([ego.ravel(), st.ravel()], axis=1).astype(np.int64)
    params = PerceptionParams()
    out = benchmark.pedantic(perceive_windows, args=(traj, windows, params, 0), rounds=3,
                             iterations=1)
    assert out.ego_heading.shape == (len(windows), 8)
    assert len(out.trk_window) > 0
    rate = len(windows) / benchmark.stats.stats.median
    benchmark.extra_info["windows_per_s"] = rate
    assert rate >= MIN_WINDOWS_PER_S
