"""The ``linear`` imputer: linear interpolation with linear extrapolation at both ends."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from t2fpv_bench.api import Imputer
from t2fpv_bench.batch import SceneBatch
from t2fpv_bench.interp import fill_linear


class LinearImputer(Imputer):
    """Fills missing history points by :func:`t2fpv_bench.interp.fill_linear` (the reference's
    pandas ``slinear`` interpolation with extrapolation); observed points are kept."""

    name: ClassVar[str] = "linear"
    version: ClassVar[str] = "1"
    api_version: ClassVar[int] = 1
    keeps_observed: ClassVar[bool] = True

    def impute(self, batch: SceneBatch) -> Any:
        """Return the filled history [A, 8, 2] (float64 numpy, or a tensor like ``batch.obs``)."""
        return linear_fill(batch)


def linear_fill(batch: SceneBatch) -> Any:
    """Return ``fill_linear(batch.obs, batch.valid)`` in the array type of ``batch.obs``."""
    obs = batch.obs
    if type(obs).__module__.startswith("torch"):
        import torch

        filled = fill_linear(obs.detach().cpu().numpy(), batch.valid.detach().cpu().numpy())
        return torch.as_tensor(filled, dtype=obs.dtype, device=obs.device)
    return fill_linear(np.asarray(obs), np.asarray(batch.valid))
