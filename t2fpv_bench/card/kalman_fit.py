"""The tracker's Kalman noise per fold, estimated from that fold's train split only.

For every fold the builder (and :mod:`.testcard`) perceives :data:`NOISE_IMAGES` ego images
evenly spaced over every (frame, ego) image of the train split's files in which the ego is
present (frame-major order, files in split order), and gathers the position errors of the true
detections against the GT; the process noise comes from the GT motion of the same files (all
pedestrians, all frames).  :mod:`t2fpv_bench.perception.noise` turns the moments into a
``KalmanNoise``; the test split of a fold is therefore tracked with noise that has never seen
the test scene.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from t2fpv_bench.perception.noise import (
    ERROR_MOMENTS,
    accel_moments,
    error_moments,
    estimate_noise,
)
from t2fpv_bench.perception.params import step_seconds
from t2fpv_bench.perception.tracker import KalmanNoise
from t2fpv_bench.raw import RawTrajectories

#: Ego images per train split whose detections estimate the measurement noise.
NOISE_IMAGES = 1000


def noise_jobs(trajs: list[RawTrajectories], params: Any, seed: int,
               n_images: int = NOISE_IMAGES) -> list[tuple[RawTrajectories, np.ndarray, Any,
                                                           int]]:
    """Return the perception jobs ``(traj, images int64 [n, 2] rows (ego column, frame row),
    params, seed)`` of a train split's files (in split order): ``n_images`` images evenly
    spaced over every (frame, ego) image with the ego present (all when fewer); files without a
    sampled image are left out."""
    from t2fpv_bench.dataset.plan import evenly_spaced

    pairs = [np.argwhere(t.present) for t in trajs]  # [n, 2] (row, col), frame-major
    picks = evenly_spaced([len(p) for p in pairs], n_images)
    return [(t, p[local][:, ::-1].astype(np.int64), params, int(seed))
            for t, p, local in zip(trajs, pairs, picks, strict=True) if len(local)]


def job_error_moments(job: tuple[RawTrajectories, np.ndarray, Any, int]) -> np.ndarray:
    """Return float64 [6] detection error moments (:func:`~t2fpv_bench.perception.noise.
    error_moments`) of the job's images."""
    from t2fpv_bench.perception import perceive_images

    traj, images, params, seed = job
    img = perceive_images(traj, images[:, 0], images[:, 1], params, seed)
    true = img.det_ped >= 0
    row = img.pair_row[img.det_pair[true]]
    gt = traj.xy[row, img.det_ped[true]]
    return error_moments(img.det_xy[true], gt)


def split_accel_moments(trajs: list[RawTrajectories]) -> np.ndarray:
    """Return the summed acceleration moments of the GT motion of ``trajs`` (each file with
    its own step time)."""
    return np.sum([accel_moments(t.xy, t.present, step_seconds(t.name)) for t in trajs], axis=0)


def fit_noise(errors: list[np.ndarray], trajs: list[RawTrajectories]
              ) -> tuple[KalmanNoise, dict[str, Any]]:
    """Return the noise estimated from the job moments ``errors`` (of :func:`noise_jobs`) and
    the GT motion of the train split ``trajs``, and the manifest record of the estimate."""
    err = np.sum(errors, axis=0) if errors else np.zeros(ERROR_MOMENTS)
    acc = split_accel_moments(trajs)
    noise = estimate_noise(err, acc)
    record = {**noise.to_dict(), "detections": int(err[0]),
              "acceleration_samples": int(acc[0]),
              "measurement_mean": [float(err[1] / err[0]), float(err[2] / err[0])]}
    return noise, record


def describe_noise(record: dict[str, Any]) -> str:
    """One line of a noise record (:func:`fit_noise`): the standard deviations of ``R`` along
    world x / y and the acceleration variance."""
    cov = record["measurement_cov"]
    return (f"R sd {cov[0][0] ** 0.5:.2f}/{cov[1][1] ** 0.5:.2f} m, accel var "
            f"{record['accel_var']:.3f} m^2/s^4")


def read_fold_noise(raw_dir: Any, fold: str, params: Any, seed: int, workers: int = 1
                    ) -> tuple[KalmanNoise | None, dict[str, Any] | None]:
    """Return the noise of ``fold`` estimated from its train split files under ``raw_dir``
    exactly as the builder does, and its record; ``(None, None)`` with ``kalman_noise``
    ``"fixed"``."""
    from pathlib import Path

    from t2fpv_bench.raw import read_split_file, split_files

    if getattr(params, "kalman_noise", "fixed") != "train":
        return None, None
    raw_dir = Path(raw_dir)
    trajs = [read_split_file(p, p.relative_to(raw_dir).as_posix())
             for p in split_files(raw_dir, fold, "train")]
    noise, records = fold_noises({fold: trajs}, params, seed, workers, progress=False)
    return noise[fold], records[fold]


def fold_noises(train: dict[str, list[RawTrajectories]], params: Any, seed: int,
                workers: int = 1, progress: bool = False
                ) -> tuple[dict[str, KalmanNoise], dict[str, Any]]:
    """Return every fold's Kalman noise estimated from its train split files ``train[fold]``
    and the manifest records of the estimates; none (two empty dicts) with ``kalman_noise``
    ``"fixed"``."""
    from t2fpv_bench.dataset.pool import run_pool

    if getattr(params, "kalman_noise", "fixed") != "train":
        return {}, {}
    jobs = {fold: noise_jobs(trajs, params, seed) for fold, trajs in train.items()}
    flat = [j for fold in train for j in jobs[fold]]
    moments = run_pool(job_error_moments, flat, workers, progress,
                       "build: Kalman noise from the train splits", "file")
    noise, records = {}, {}
    offset = 0
    for fold, trajs in train.items():
        n = len(jobs[fold])
        noise[fold], records[fold] = fit_noise(moments[offset:offset + n], trajs)
        offset += n
    return noise, records
