"""The CoFE variants of the paper's Table V: ``replace="all"`` hands on every detection point,
``stage="separate"`` trains CoFE first, alone, and freezes it for the predictor stage (also in a
whole run, where the stage is recorded)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from t2fpv_bench.api import plugin_label
from t2fpv_bench.correctors.cofe import CoFE
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.imputers.linear import LinearImputer
from t2fpv_bench.runs import RunConfig, run
from t2fpv_bench.runs.plugins import PluginSet, stage_spec
from t2fpv_bench.runs.stages import train_corrector_alone, train_predictor, trains_separately
from t2fpv_bench.testing import check_corrector, filled_history, make_batch
from t2fpv_bench.training.loop import StageSettings
from t2fpv_bench.training.profiles import get_profile
from tests import support as S


def _setup(seed: int = 0):
    batch = make_batch(num_scenes=3, agents_per_scene=4, missing_rate=0.4, training=True,
                       seed=seed)
    return batch.to_torch(dtype=torch.float32), torch.as_tensor(filled_history(batch))


def test_options_recorded_and_checked() -> None:
    assert CoFE().get_config() == {"mode": "faithful", "layer_norm": True, "stage": "joint",
                                   "replace": "missing"}
    c = CoFE(stage="separate", replace="all")
    assert c.get_config()["stage"] == "separate" and c.get_config()["replace"] == "all"
    assert c.trains_separately and not CoFE().trains_separately
    assert CoFE().keeps_observed and not c.keeps_observed
    for bad in ({"stage": "apart"}, {"replace": "some"}, {"stage": "separate", "mode": "e2e"}):
        with pytest.raises(ValueError, match="CoFE"):
            CoFE(**bad)


def test_replace_all_replaces_observed_points_but_not_the_ego() -> None:
    torch.manual_seed(0)
    c = CoFE(replace="all")
    check_corrector(c)  # no keeps_observed promise, the ego still kept
    batch, hist = _setup()
    _, absolute = c.refine(hist)
    det = ~batch.is_ego
    for out in (c.correct(batch.inference(), hist), c.loss(batch, hist)[1]):
        assert torch.equal(out[batch.is_ego], hist[batch.is_ego])
        torch.testing.assert_close(out[det], absolute[det])  # observed points too
        observed = batch.valid & det[:, None]
        assert observed.sum() > 5 and (out[observed] - hist[observed]).abs().min() > 0


def _state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_separate_corrector_trains_alone_then_stays_frozen(tiny_ds: Path, tmp_path: Path):
    ds, profile = Dataset.open(tiny_ds), get_profile("smoke")
    torch.manual_seed(0)
    imputer, corrector, predictor = LinearImputer(), CoFE(stage="separate"), S.TinyPredictor()
    assert trains_separately(corrector)
    start = _state(corrector)
    stage = train_corrector_alone(ds, "eth", profile, 1, imputer, corrector,
                                  tmp_path / "c.pt", "fp", False, freeze=True)
    trained = _state(corrector)
    assert any(not torch.equal(start[k], trained[k]) for k in start)  # the corrector stage
    assert len(stage["epochs"]) == profile.epochs and stage["best_val_history_error"] > 0
    assert not any(p.requires_grad for p in corrector.parameters())
    settings = StageSettings.from_spec(stage_spec(corrector, predictor), profile.epochs,
                                       profile.max_train_batches)
    gain = predictor.gain.detach().clone()
    result = train_predictor(ds, "eth", profile, 1, settings, imputer, corrector, predictor,
                             tmp_path / "p.pt", "fp", False)
    after = _state(corrector)
    assert all(torch.equal(trained[k], after[k]) for k in trained)  # frozen
    assert not torch.equal(gain, predictor.gain)  # while the predictor trained
    assert set(result.epoch_log[0]["train_losses"]) == {plugin_label(predictor)}


def test_run_records_the_separate_corrector_stage(tiny_ds: Path, tmp_path: Path) -> None:
    options = {"stage": "separate", "replace": "all"}
    cfg = RunConfig(imputer="linear", predictor=f"{S.__name__}:TinyPredictor", corrector="cofe",
                    corrector_options=options, dataset=tiny_ds, out=tmp_path / "r",
                    profile="smoke", folds=["eth"], progress=False)
    rec = run(cfg)
    assert rec["plugin_config"]["corrector"] == {**CoFE().get_config(), **options}
    fold = rec["folds"]["eth"]
    corr = fold["training"]["corrector_stage"]
    assert len(corr["epochs"]) == 2 and corr["best_epoch"] in (1, 2)
    assert set(fold["training"]["epochs"][0]["train_losses"]) == {"predictor 'tiny'"}
    assert fold["train_time_s"] >= corr["train_time_s"] > 0
    assert PluginSet.load(cfg).options["corrector"] == options
    # the weights file holds the frozen corrector too, as tested
    from t2fpv_bench.weights import read_weights

    weights = read_weights(tmp_path / "r" / fold["training"]["weights_file"])
    assert set(weights.plugins) == {"corrector", "predictor"}
    # replace=all: the observed detection points the predictor got are CoFE's, the ego's not
    test = Dataset.open(tiny_ds).split("eth", "test").arrays
    with np.load(tmp_path / "r" / "histories" / "eth.npz") as npz:
        moved = np.abs(npz["final"] - npz["imputed"]).max(axis=-1) > 0
    observed = test["valid"] & ~test["is_ego"][:, None]
    assert moved[observed].all() and not moved[test["is_ego"]].any()
