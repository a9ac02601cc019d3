"""Location-balanced 15 % subsample of train/val."""

from __future__ import annotations

import numpy as np
import pytest

from t2fpv_bench.dataset.balance import balanced_windows, location_of, location_quotas
from t2fpv_bench.errors import RawDataError


def test_location_of_file_names():
    assert location_of("eth/train/biwi_eth_train.txt") == "eth"
    assert location_of("biwi_hotel_val.txt") == "hotel"
    assert location_of("univ/test/students003.txt") == "univ"
    assert location_of("uni_examples_train.txt") == "univ"
    assert location_of("crowds_zara03_val.txt") == "zara"
    with pytest.raises(RawDataError, match="location"):
        location_of("other.txt")


def test_quotas_smallest_first_with_redistribution():
    # target 100 over 4 locations: eth has only 10 -> the other 90 spread over the rest
    q = location_quotas({"eth": 10, "hotel": 1000, "univ": 25, "zara": 1000}, 100)
    assert q == {"eth": 10, "univ": 25, "hotel": 32, "zara": 33}
    assert sum(q.values()) == 100
    assert location_quotas({"a": 5, "b": 5}, 100) == {"a": 5, "b": 5}


def test_balanced_windows_takes_whole_windows_until_quota():
    loc = np.array(["eth"] * 4 + ["zara"] * 40)
    agents = np.array([1] * 4 + [3] * 40)
    keep = balanced_windows(loc, agents, fraction=0.15, seed=1)
    # total 124 agents -> target 18: eth takes all 4 windows (4 agents), zara gets 14 -> 5 windows
    assert np.all(np.diff(keep) > 0)
    assert (keep < 4).sum() == 4
    assert agents[keep[keep >= 4]].sum() == 15
    # deterministic, and depends on the seed
    assert np.array_equal(keep, balanced_windows(loc, agents, fraction=0.15, seed=1))
    assert not np.array_equal(keep, balanced_windows(loc, agents, fraction=0.15, seed=2))


def test_window_that_reaches_the_share_exactly_is_followed_by_one_more():
    # the reference keeps a window while (share - taken) >= 0
    loc = np.array(["hotel"] * 10 + ["zara"] * 10)
    agents = np.ones(20, dtype=np.int64)
    keep = balanced_windows(loc, agents, fraction=0.2, seed=1)  # target 4: 2 per location
    assert (keep < 10).sum() == 3 and (keep >= 10).sum() == 3


def test_empty():
    assert balanced_windows(np.array([]), np.array([])).size == 0
