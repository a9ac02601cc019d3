"""A run records the declared training spec beside the settings it trained with, the paper
profile trains the declared epochs, and a spec's ``val_loss`` selection picks the best epoch."""

from __future__ import annotations

import copy
from typing import ClassVar

import pytest
import torch

from t2fpv_bench.api import TrainingSpec
from t2fpv_bench.batch import TrainingBatch
from t2fpv_bench.runs import RunConfig, run
from t2fpv_bench.runs.record import RecordError, validate_record
from tests.support import ScheduledPredictor


class LossSelected(ScheduledPredictor):
    """Validation minADE is best at epoch 2 (offset 0), the validation loss at epoch 4
    (offset 2.5); four declared epochs."""

    name: ClassVar[str] = "losssel"
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(lr=1e-3, epochs=4,
                                                         selection="val_loss")

    def loss(self, batch: TrainingBatch, history: torch.Tensor) -> torch.Tensor:
        return (self.offset - 2.5) ** 2 + 0.0 * self.gain.sum() + (self.shift ** 2).sum()


@pytest.fixture(scope="module")
def rec(tiny_ds, tmp_path_factory) -> dict:
    return run(RunConfig(imputer="linear", predictor=f"{__name__}:LossSelected",
                         profile="paper", folds=["eth"], dataset=tiny_ds,
                         out=tmp_path_factory.mktemp("r") / "r", progress=False))


def test_paper_run_selects_by_val_loss_and_records_the_declared_spec(rec) -> None:
    f = rec["folds"]["eth"]
    assert rec["training"]["epochs"] == 4 and len(f["training"]["epochs"]) == 4
    assert rec["training"]["declared"] == LossSelected.training_spec.to_dict()
    assert rec["training"]["declared_by"] == "predictor 'losssel'"
    assert rec["training"]["selection"] == "val_loss"
    assert rec["profile"]["deviation"] == {"predictor": {}}
    assert f["best_epoch"] == 4 and f["training"]["selection"] == "val_loss"
    assert f["training"]["best_val_min_ade"] is None
    assert [round(e["val_score"], 6) for e in f["training"]["epochs"]] == [0.25, 6.25, 1.0, 0.0]
    assert [e["lr"] for e in f["training"]["epochs"]] == [1e-3] * 4


@pytest.mark.parametrize("path, value", [
    (("training", "selection"), "val_fde"),
    (("training", "optimizer"), "RMSprop"),
    (("training", "declared", "batch_scenes"), 0),
    (("profile", "deviation", "corrector"), {}),
    (("profile", "deviation", "predictor", "lr"), {"reference": 1e-4}),
    (("folds", "eth", "training", "epochs", 0, "lr"), 0.0),
])
def test_schema_refuses_a_bad_training_or_profile_field(rec, path, value) -> None:
    validate_record(rec, "ok")
    legacy = copy.deepcopy(rec)  # records written before the selection metric was a choice
    legacy["training"]["selection"] = "best validation min_ade"
    validate_record(legacy, "legacy")
    bad = copy.deepcopy(rec)
    node = bad
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(RecordError):
        validate_record(bad, "bad")
