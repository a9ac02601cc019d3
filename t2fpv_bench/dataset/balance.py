"""Location-balanced subsampling of the train and val splits (the reference's 15 % rule).

Locations: ``eth`` (biwi_eth), ``hotel`` (biwi_hotel), ``univ`` (students* and uni_* files) and
``zara`` (crowds_zara* files).  The windows of a split are shuffled with seed 1; the target
``floor(fraction x total agents)`` is split evenly over the locations present, the smallest
location first, each taking at most what it has, the remainder going to the larger ones.  A
location takes whole windows in shuffled order while the agents taken so far do not exceed its
share (the reference keeps a window while ``share - taken >= 0``, so it overshoots by up to one
window).  "Agents" are the egos of a window (the pedestrians with all 20 frames), counted before
perception, as in the reference.
"""

from __future__ import annotations

import numpy as np

from t2fpv_bench.errors import RawDataError

#: Fraction of agents kept in train and val.
FRACTION = 0.15
#: Seed of the window shuffle (the reference's).
SHUFFLE_SEED = 1
LOCATIONS: tuple[str, ...] = ("eth", "hotel", "univ", "zara")


def location_of(file_name: str) -> str:
    """Return the location of a raw split file from its base name."""
    base = file_name.replace("\\", "/").rsplit("/", 1)[-1].lower()
    if base.startswith("biwi_eth"):
        return "eth"
    if base.startswith("biwi_hotel"):
        return "hotel"
    if base.startswith(("students", "uni")):
        return "univ"
    if base.startswith("crowds_zara"):
        return "zara"
    raise RawDataError(
        f"{file_name}: cannot tell its location (expected a name starting with biwi_eth, "
        "biwi_hotel, students, uni or crowds_zara)"
    )


def location_quotas(available: dict[str, int], target: int) -> dict[str, int]:
    """Split ``target`` evenly over the locations, smallest first, capped by ``available``."""
    quotas: dict[str, int] = {}
    remaining = int(target)
    order = sorted(available, key=lambda loc: (available[loc], loc))
    for i, loc in enumerate(order):
        share = remaining // (len(order) - i)
        take = min(share, available[loc])
        quotas[loc] = take
        remaining -= take
    return quotas


def balanced_windows(window_location: np.ndarray, window_agents: np.ndarray,
                     fraction: float = FRACTION, seed: int = SHUFFLE_SEED) -> np.ndarray:
    """Return the sorted indices of the windows kept by the location-balanced subsample.

    ``window_location`` [N] names each window's location and ``window_agents`` [N] counts its
    agents (egos); windows are given in canonical order.
    """
    loc = np.asarray(window_location)
    agents = np.asarray(window_agents, dtype=np.int64)
    n = len(loc)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    target = int(np.floor(fraction * agents.sum() + 1e-9))
    available = {str(name): int(agents[loc == name].sum()) for name in np.unique(loc)}
    quotas = location_quotas(available, target)
    perm = np.random.RandomState(seed).permutation(n)
    keep = np.zeros(n, dtype=bool)
    for name, quota in quotas.items():
        idx = perm[loc[perm] == name]  # this location's windows in shuffled order
        before = np.cumsum(agents[idx]) - agents[idx]  # agents taken before each window
        keep[idx[before <= quota]] = True
    return np.nonzero(keep)[0].astype(np.int64)
