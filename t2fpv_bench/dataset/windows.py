"""Sliding windows over a raw split file: which (window start, ego) pairs make scenes.

A window is 20 consecutive frames (8 observed + 12 future) of the file's sorted unique frame ids,
starting at every frame step (Social GAN's rule).  A pedestrian counts in a window when it is
present in all 20 frames; a window is kept when at least 2 pedestrians count; every counted
pedestrian is the ego of one scene.
"""

from __future__ import annotations

import numpy as np

from t2fpv_bench.batch import OBS_LEN, PRED_LEN
from t2fpv_bench.raw import RawTrajectories

#: Frames per window.
SEQ_LEN = OBS_LEN + PRED_LEN
#: Fewest full-track pedestrians a window needs.
MIN_AGENTS = 2


def full_track_mask(present: np.ndarray, seq_len: int = SEQ_LEN) -> np.ndarray:
    """Return bool [W, P]: pedestrian ``p`` is present in all frames of window ``w``.

    ``present`` is bool [T, P]; windows start at rows ``0 .. T - seq_len`` (W = T - seq_len + 1,
    zero when the file is shorter than a window).
    """
    present = np.asarray(present, dtype=bool)
    t, p = present.shape
    if t < seq_len:
        return np.zeros((0, p), dtype=bool)
    cs = np.zeros((t + 1, p), dtype=np.int32)
    np.cumsum(present, axis=0, out=cs[1:])
    return (cs[seq_len:] - cs[:-seq_len]) == seq_len


def ego_windows(traj: RawTrajectories, seq_len: int = SEQ_LEN,
                min_agents: int = MIN_AGENTS) -> np.ndarray:
    """Return int64 [N, 2] rows ``(ego column in traj.ped_ids, start row in traj.frames)``.

    Ordered by window start, then pedestrian id (``ped_ids`` is sorted).
    """
    full = full_track_mask(traj.present, seq_len)
    full &= (full.sum(axis=1) >= min_agents)[:, None]
    start, col = np.nonzero(full)  # row-major: by start, then column
    return np.stack([col, start], axis=1).astype(np.int64)


def agents_in_window(traj: RawTrajectories, start: int, seq_len: int = SEQ_LEN) -> np.ndarray:
    """Return the columns of the pedestrians present in all frames of the window at ``start``."""
    pres = traj.present[start:start + seq_len]
    if pres.shape[0] < seq_len:
        return np.zeros(0, dtype=np.int64)
    return np.nonzero(pres.all(axis=0))[0].astype(np.int64)
