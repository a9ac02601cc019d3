"""The full `bev` dataset from the shared raw data (about 10 s): counts and the control card."""

from __future__ import annotations

import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.dataset.build import build_dataset
from t2fpv_bench.raw import FOLDS, SPLITS


@pytest.fixture(scope="module")
def full_bev(raw_dir, tmp_path_factory):
    return Dataset.open(build_dataset(raw_dir, tmp_path_factory.mktemp("full") / "bev",
                                      source="bev", workers=1, progress=False))


def test_full_bev_counts_and_card(full_bev):
    stats = full_bev.stats
    test_ego = {f: stats[f]["test"]["num_ego"] for f in FOLDS}
    # eth, hotel, univ: paper Table IV; zara1/zara2: what the same rule gives
    assert test_ego == {"eth": 181, "hotel": 1053, "univ": 24334, "zara1": 2253, "zara2": 5833}
    assert len(full_bev.manifest["raw_files"]) == 74
    for fold in FOLDS:
        for split in SPLITS:
            s = stats[fold][split]
            assert s["det_hist_ade"] == 0.0 and s["fpv_error_rate"] == 0.0
    # train/val: a 15 % subsample (whole windows, so a little above the target)
    assert stats["eth"]["train"]["num_ego"] == 4497
    assert stats["eth"]["val"]["num_ego"] == 816
    sd = full_bev.split("univ", "test")
    assert sorted(set(sd.arrays["raw_files"].tolist())) == ["univ/test/students001.txt",
                                                           "univ/test/students003.txt"]
    assert sd.num_scenes == 24334
