"""The run-time estimate: its per-fold arithmetic by hand, and estimate_run on a real dataset
with the timings fixed (so the profile's caps, the validation cap included, are checked)."""

from __future__ import annotations

import math

import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.runs import RunConfig
from t2fpv_bench.runs import estimate as E
from t2fpv_bench.runs.plugins import PluginSet
from t2fpv_bench.training.loop import StageSettings
from t2fpv_bench.training.profiles import Profile


def test_fold_seconds_by_hand() -> None:
    # (scenes, agents): 100 train scenes of 4 agents, 50 val scenes of 2, 40 test scenes of 10
    sizes = {"train": (100, 400), "val": (50, 100), "test": (40, 400)}
    stage = StageSettings(epochs=2, lr=1e-3, batch_scenes=32, max_train_batches=3)
    # Catches: scenes counted where agents cost (the test split's 400 agents, not 40 scenes),
    # a capped stage charged for every batch, the val cap ignored.
    # test 400 x 0.01; 2 epochs x (3 of 4 batches: 300 agents x 0.01 s + 10 of 50 val scenes:
    # 20 agents x 0.01 s)
    assert E.fold_seconds(sizes, 10, stage, 0.01, None, 0.0, 0.01) == pytest.approx(
        4 + 2 * (3 + 0.2))
    # no cap: all 400 train agents and all 100 val agents
    free = StageSettings(epochs=2, lr=1e-3, batch_scenes=32)
    assert E.fold_seconds(sizes, None, free, 0.01, None, 0.0, 0.01) == pytest.approx(
        4 + 2 * (4 + 1))
    # an imputer stage of its own batch size and cap (5 of 10 batches), one epoch
    imp = StageSettings(epochs=1, lr=1e-3, batch_scenes=10, max_train_batches=5)
    assert E.fold_seconds(sizes, 10, None, 0.0, imp, 0.05, 0.01) == pytest.approx(
        4 + 200 * 0.05 + 0.2)


def test_timed_scenes_are_spread_over_the_split() -> None:
    # Catches: the first scenes timed (a split's first scenes hold fewer agents than its
    # average: 58 agents in eth's first 32 train scenes, 160 on average), an index past the end.
    assert E.spread(4, 10).tolist() == [0, 3, 6, 9]
    assert E.spread(32, 5).tolist() == [0, 1, 2, 3, 4] and E.spread(3, 0).size == 0


def test_estimate_run_applies_the_profiles_caps(tiny_ds, monkeypatch) -> None:
    monkeypatch.setattr(E, "_time", lambda fn, repeat: 0.5)  # the inference chunk
    monkeypatch.setattr(E, "_step_time", lambda modules, loss: 2.0 if modules else 0.0)
    ds = Dataset.open(tiny_ds)
    plugins = PluginSet.load(RunConfig(imputer="linear", predictor="tests.support:TinyPredictor"))
    prof = Profile("capped", epochs=3, max_train_batches=1, max_val_scenes=1, imputer_epochs=1,
                   description="test")
    settings = StageSettings(epochs=3, lr=1e-3, batch_scenes=32, max_train_batches=1)
    folds = ["eth", "hotel"]
    est = E.estimate_run(plugins, ds, prof, folds, settings, None)
    val0 = ds.split("eth", "val").training_batch().inference()
    chunk_agents = val0.select_scenes(E.spread(E.INFER_SCENES, val0.num_scenes)).num_agents
    infer = 0.5 / chunk_agents
    assert est["inference_s_per_agent"] == pytest.approx(infer)
    assert est["train_step_s"] == 2.0
    step = 2.0 / est["train_step_agents"]
    for fold in folds:
        (n_train, a_train), (n_val, a_val), (_, a_test) = (
            (sp.num_scenes, sp.num_agents) for sp in (ds.split(fold, s)
                                                      for s in ("train", "val", "test")))
        assert n_val > 1  # so that the validation cap changes the estimate
        batches = math.ceil(n_train / 32)
        expect = a_test * infer + 3 * (a_train / batches * step + a_val / n_val * infer)
        assert est["per_fold_s"][fold] == pytest.approx(expect)
    assert est["estimated_s"] == pytest.approx(sum(est["per_fold_s"].values()))
    assert math.isfinite(est["estimated_s"])


def test_a_corrector_trained_alone_is_a_stage_of_its_own(tiny_ds, monkeypatch) -> None:
    from t2fpv_bench.correctors.cofe import CoFE

    monkeypatch.setattr(E, "_time", lambda fn, repeat: 0.5)
    # the corrector's own step 2 s; the predictor's step 3 s (with the corrector in it: 2 s)
    monkeypatch.setattr(E, "_step_time", lambda modules, loss: 2.0 if any(
        isinstance(m, CoFE) for m in modules) else 3.0)
    ds = Dataset.open(tiny_ds)
    prof = Profile("capped", epochs=3, max_train_batches=1, max_val_scenes=1, imputer_epochs=1,
                   description="test")
    settings = StageSettings(epochs=3, lr=1e-3, batch_scenes=32, max_train_batches=1)
    config = RunConfig(imputer="linear", predictor="tests.support:TinyPredictor",
                       corrector="cofe", corrector_options={"stage": "separate"})
    est = E.estimate_run(PluginSet.load(config), ds, prof, ["eth"], settings, None)
    # Catches: the separate stage left out of the estimate (as before), or the corrector timed
    # inside the predictor's step although it is frozen by then.
    assert (est["train_step_s"], est["corrector_step_s"]) == (3.0, 2.0)
    c = prof.stage_settings(CoFE.training_spec, "cofe")
    (n_train, a_train), (n_val, a_val), (_, a_test) = (
        (sp.num_scenes, sp.num_agents) for sp in (ds.split("eth", s)
                                                  for s in ("train", "val", "test")))
    val0 = ds.split("eth", "val").training_batch().inference()
    infer = 0.5 / val0.select_scenes(E.spread(E.INFER_SCENES, val0.num_scenes)).num_agents
    assert est["inference_s_per_agent"] == pytest.approx(infer)
    agents = est["train_step_agents"]
    batches = math.ceil(n_train / 32)
    c_all = math.ceil(n_train / c.batch_scenes)
    c_used = min(c_all, c.max_train_batches or c_all)
    expect = (a_test * infer + 3 * (a_train / batches * 3.0 / agents + a_val / n_val * infer)
              + c.epochs * (a_train * c_used / c_all * 2.0 / agents + a_val / n_val * infer))
    assert est["per_fold_s"]["eth"] == pytest.approx(expect)
    joint = E.estimate_run(PluginSet.load(RunConfig(
        imputer="linear", predictor="tests.support:TinyPredictor", corrector="cofe")), ds, prof,
        ["eth"], settings, None)
    assert (joint["train_step_s"], joint["corrector_step_s"]) == (2.0, 0.0)


def test_the_estimate_is_timed_on_the_runs_thread_count(monkeypatch) -> None:
    import torch

    seen = []

    def fake(plugins, ds, profile, folds, settings, imputer_settings, device):
        seen.append(torch.get_num_threads())
        return {"estimated_s": 1.0, "per_fold_s": {"eth": 1.0}, "train_step_s": 0.1,
                "corrector_step_s": 0.0}

    monkeypatch.setattr(E, "estimate_run", fake)
    plugins = PluginSet.load(RunConfig(imputer="linear", predictor="tests.support:TinyPredictor"))
    prof = Profile("p", epochs=1, max_train_batches=None, max_val_scenes=None,
                   imputer_epochs=None, description="test")
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        E.announce_estimate(plugins, None, prof, ["eth"], None, "cpu", 1, progress=False)
        # Catches: a grid's parent process timing its cells on torch's default thread count
        # (measured: a VRNN step 100x slower on a busy 2-core machine, a 23 h "estimate"),
        # and the caller's own thread count not restored afterwards.
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
