"""Linear interpolation with linear extrapolation of partly observed tracks, vectorised.

This is the reference's ``pandas.interpolate(method="slinear", fill_value="extrapolate",
limit_direction="both")`` along the time axis, applied to every track at once.
"""

from __future__ import annotations

import numpy as np


def fill_linear(xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill the invalid steps of ``xy`` [N, T, D] from the valid ones (``valid`` [N, T]).

    Between two valid steps the value is interpolated linearly; before the first and after the
    last valid step it is extrapolated along the line through the two nearest valid steps.  A
    track with a single valid step is held constant; one with none stays NaN.  Valid steps are
    returned unchanged.
    """
    xy = np.asarray(xy, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    n, t = valid.shape
    steps = np.arange(t)
    big = t + 1
    # index of the previous / next valid step for every step (or sentinel)
    prev_idx = np.where(valid, steps, -1)
    prev_idx = np.maximum.accumulate(prev_idx, axis=1)
    next_idx = np.where(valid, steps, big)
    next_idx = np.flip(np.minimum.accumulate(np.flip(next_idx, axis=1), axis=1), axis=1)
    count = valid.sum(axis=1)
    # first two and last two valid steps, for extrapolation
    order = np.argsort(~valid, axis=1, kind="stable")  # valid steps first, in time order
    first0 = order[:, 0]
    first1 = np.where(count >= 2, order[:, np.minimum(1, t - 1)], first0)
    last_pos = np.maximum(count - 1, 0)
    rows = np.arange(n)
    last0 = order[rows, last_pos]
    last1 = order[rows, np.maximum(last_pos - 1, 0)]

    lo = prev_idx.copy()
    hi = next_idx.copy()
    before = prev_idx < 0
    after = next_idx >= big
    lo = np.where(before, first0[:, None], lo)
    hi = np.where(before, first1[:, None], hi)
    lo = np.where(after, last1[:, None], lo)
    hi = np.where(after, last0[:, None], hi)
    lo = np.clip(lo, 0, t - 1)
    hi = np.clip(hi, 0, t - 1)
    x_lo = np.take_along_axis(xy, lo[..., None], axis=1)
    x_hi = np.take_along_axis(xy, hi[..., None], axis=1)
    span = (hi - lo).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span != 0, (steps[None, :] - lo) / np.where(span == 0, 1, span), 0.0)
    out = x_lo + w[..., None] * (x_hi - x_lo)
    out = np.where(valid[..., None], xy, out)
    out[count == 0] = np.nan
    return out
