"""The constant-velocity predictor: a strong, training-free baseline.

Each agent keeps walking with the velocity of the last step of its (imputed) history.  The K
samples rotate that velocity by an angle drawn from a zero-mean normal distribution, in the
manner of the sampling constant-velocity model of Schöller et al. (2020, "What the constant
velocity model can teach us about pedestrian motion prediction"); sample 0 can be kept
noise-free so that the best-of-K error is never worse than the plain constant-velocity one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from t2fpv_bench.api import Predictor
from t2fpv_bench.batch import PRED_LEN, SceneBatch
from t2fpv_example import __version__


class ConstantVelocityPredictor(Predictor):
    """Constant-velocity extrapolation with angular noise between the K samples.

    ``angle_std_deg``: standard deviation (degrees) of the rotation applied to the velocity of
    each sample.  ``noise_free_first``: sample 0 is the unrotated prediction.
    ``velocity_steps``: the velocity is the mean displacement over the last that many steps of
    the history (1 = the last step).
    """

    name = "cv"
    version = __version__
    api_version = 1  # the plugin API this class is written against

    def __init__(
        self, angle_std_deg: float = 25.0, noise_free_first: bool = True, velocity_steps: int = 1
    ) -> None:
        if not (math.isfinite(angle_std_deg) and angle_std_deg >= 0):
            raise ValueError(f"angle_std_deg must be a finite number >= 0, got {angle_std_deg}")
        if not 1 <= int(velocity_steps) <= 7:
            raise ValueError(f"velocity_steps must lie in [1, 7], got {velocity_steps}")
        self.angle_std_deg = float(angle_std_deg)
        self.noise_free_first = bool(noise_free_first)
        self.velocity_steps = int(velocity_steps)

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> np.ndarray:
        """Return [A, k, 12, 2] float32 absolute positions (same seed, same samples)."""
        hist = np.asarray(history, dtype=np.float64)
        n = self.velocity_steps
        last = hist[:, -1]
        velocity = (hist[:, -1] - hist[:, -1 - n]) / n  # metres per step, [A, 2]
        rng = np.random.default_rng(seed)
        theta = rng.normal(0.0, math.radians(self.angle_std_deg), (hist.shape[0], k))
        if self.noise_free_first and k > 0:
            theta[:, 0] = 0.0
        cos, sin = np.cos(theta), np.sin(theta)
        vx, vy = velocity[:, None, 0], velocity[:, None, 1]
        rotated = np.stack([cos * vx - sin * vy, sin * vx + cos * vy], axis=-1)  # [A, k, 2]
        steps = np.arange(1, PRED_LEN + 1, dtype=np.float64)[None, None, :, None]
        pred = last[:, None, None, :] + steps * rotated[:, :, None, :]
        return pred.astype(np.float32)
