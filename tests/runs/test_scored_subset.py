"""A profile with ``max_test_scenes`` (smoke) scores a fixed seeded subset of the test scenes,
and every fold record says so (``scored_subset``); the profiles that score everything record
``None`` and keep their recorded profile form."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.predictions import read_predictions
from t2fpv_bench.runs import RunConfig, run
from t2fpv_bench.runs.stages import val_subset
from t2fpv_bench.training.profiles import PROFILES

SUP = "tests.support"


def test_profiles_record_the_test_subset_only_when_they_have_one() -> None:
    assert PROFILES["smoke"].max_test_scenes == 500
    assert PROFILES["smoke"].to_dict()["max_test_scenes"] == 500
    for name in ("paper", "quick"):
        assert PROFILES[name].max_test_scenes is None
        assert "max_test_scenes" not in PROFILES[name].to_dict()


def test_a_capped_profile_scores_and_records_a_seeded_scene_subset(tiny_ds: Path,
                                                                   tmp_path: Path) -> None:
    profile = dataclasses.replace(PROFILES["smoke"], max_test_scenes=3)
    rec = run(RunConfig(imputer="linear", predictor=f"{SUP}:TinyPredictor", profile=profile,
                        folds=("eth",), dataset=tiny_ds, out=tmp_path / "run", progress=False,
                        seed=4))
    test = Dataset.open(tiny_ds).split("eth", "test")
    assert test.num_scenes > 3
    chosen = test.subset(val_subset(test.num_scenes, 3, 4))
    fold = rec["folds"]["eth"]
    assert fold["scored_subset"] == {"scenes": 3, "agents": chosen.num_agents,
                                     "of_scenes": test.num_scenes,
                                     "of_agents": test.num_agents, "seed": 4}
    assert (fold["num_scenes"], fold["num_agents"]) == (3, chosen.num_agents)
    assert rec["profile"]["max_test_scenes"] == 3
    preds = read_predictions(tmp_path / "run" / fold["predictions"])
    for key, values in chosen.agent_keys().items():
        np.testing.assert_array_equal(preds.keys[key], values)


def test_split_subset_keeps_the_chosen_scenes_rows(tiny_ds: Path) -> None:
    test = Dataset.open(tiny_ds).split("eth", "test")
    start = test.arrays["scene_start"]
    part = test.subset([2, 0])
    rows = np.r_[start[2]:start[3], start[0]:start[1]]
    np.testing.assert_array_equal(part.arrays["scene_start"],
                                  [0, start[3] - start[2], len(rows)])
    for key in ("obs", "gt_fut", "is_ego", "agent_id", "file_index"):
        np.testing.assert_array_equal(part.arrays[key], test.arrays[key][rows])
    np.testing.assert_array_equal(part.arrays["raw_files"], test.arrays["raw_files"])
    assert part.arrays["is_ego"][part.arrays["scene_start"][:-1]].all()
