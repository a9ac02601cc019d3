"""The ``smooth`` imputer: the linear fill, then Holt double exponential smoothing.

Holt's method on the absolute positions ``x_0 .. x_7`` of each history, with
``alpha = beta = 0.5``, ``level_0 = x_0`` and ``trend_0 = 0``::

    level_t = alpha * x_t + (1 - alpha) * (level_{t-1} + trend_{t-1})
    trend_t = beta * (level_t - level_{t-1}) + (1 - beta) * trend_{t-1}

The smoothed history is ``level_0 .. level_7``.  The recursion is linear in ``x``, so it is
precomputed once as an 8 x 8 matrix and applied to every agent with one matrix product; the same
function works on numpy arrays and (differentiably) on torch tensors.  It smooths every point,
observed ones and the ego's included, as the reference does; it runs in
:meth:`SmoothImputer.postprocess`, i.e. after the corrector (imputer -> CoFE -> smoothing).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, ClassVar

import numpy as np

from t2fpv_bench.api import Imputer
from t2fpv_bench.batch import SceneBatch
from t2fpv_bench.imputers.linear import linear_fill

ALPHA = 0.5
BETA = 0.5


@lru_cache(maxsize=16)
def holt_matrix(steps: int, alpha: float = ALPHA, beta: float = BETA) -> np.ndarray:
    """Return the [steps, steps] float64 matrix ``M`` with ``level = M @ x`` (read-only)."""
    eye = np.eye(steps)
    level = np.empty((steps, steps))
    level[0] = eye[0]
    trend = np.zeros(steps)
    for t in range(1, steps):  # over the 8 time steps, once: builds the linear map
        level[t] = alpha * eye[t] + (1 - alpha) * (level[t - 1] + trend)
        trend = beta * (level[t] - level[t - 1]) + (1 - beta) * trend
    level.setflags(write=False)
    return level


def holt_smooth(history: Any, alpha: float = ALPHA, beta: float = BETA) -> Any:
    """Return Holt-smoothed ``history`` [..., T, 2] (numpy array or torch tensor, same type)."""
    steps = history.shape[-2]
    m = holt_matrix(int(steps), float(alpha), float(beta))
    if type(history).__module__.startswith("torch"):
        import torch

        dtype = history.dtype if history.is_floating_point() else torch.float32
        mt = torch.tensor(np.array(m), dtype=dtype, device=history.device)
        return torch.einsum("ts,...sd->...td", mt, history.to(dtype))
    arr = np.asarray(history)
    dtype = arr.dtype if np.issubdtype(arr.dtype, np.floating) else np.float64
    return np.einsum("ts,...sd->...td", m.astype(dtype), arr.astype(dtype, copy=False))


class SmoothImputer(Imputer):
    """Linear fill (:meth:`impute`), then Holt smoothing of every history (:meth:`postprocess`,
    run after the corrector).  Observed points change too: ``keeps_observed`` is False."""

    name: ClassVar[str] = "smooth"
    version: ClassVar[str] = "1"
    api_version: ClassVar[int] = 1
    keeps_observed: ClassVar[bool] = False

    def __init__(self, alpha: float = ALPHA, beta: float = BETA) -> None:
        if not (0.0 < alpha <= 1.0 and 0.0 <= beta <= 1.0):
            raise ValueError(f"alpha must be in (0, 1] and beta in [0, 1], got {alpha}, {beta}")
        self.alpha = float(alpha)
        self.beta = float(beta)

    def impute(self, batch: SceneBatch) -> Any:
        """Return the linearly filled history [A, 8, 2] (smoothing follows in postprocess)."""
        return linear_fill(batch)

    def postprocess(self, history: Any) -> Any:
        """Return the Holt-smoothed history [A, 8, 2]."""
        return holt_smooth(history, self.alpha, self.beta)
