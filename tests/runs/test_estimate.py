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
    sizes = {"train": 100, "val": 50, "test": 40}
    stage = StageSettings(epochs=2, lr=1e-3, batch_scenes=32, max_train_batches=3)
    # test 40 x 0.1; 2 epochs x (3 capped batches x 1.0 s + 10 capped val scenes x 0.1 s)
    assert E.fold_seconds(sizes, 10, stage, 1.0, None, 0.0, 0.1) == pytest.approx(12.0)
    # no cap: 4 batches of 32 and all 50 val scenes
    free = StageSettings(epochs=2, lr=1e-3, batch_scenes=32)
    assert E.fold_seconds(sizes, None, free, 1.0, None, 0.0, 0.1) == pytest.approx(22.0)
    # an imputer stage of its own batch size (10 batches of 10), one epoch, 0.5 s a step
    imp = StageSettings(epochs=1, lr=1e-3, batch_scenes=10)
    assert E.fold_seconds(sizes, 10, None, 0.0, imp, 0.5, 0.1) == pytest.approx(4 + 5 + 1)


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
    n_val0 = ds.split("eth", "val").num_scenes
    infer = 0.5 / min(E.INFER_SCENES, n_val0)
    assert est["inference_s_per_scene"] == pytest.approx(infer)
    assert est["train_step_s"] == 2.0
    for fold in folds:
        n_val, n_test = (ds.split(fold, s).num_scenes for s in ("val", "test"))
        assert n_val > 1  # so that the validation cap changes the estimate
        expect = n_test * infer + 3 * (1 * 2.0 + 1 * infer)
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
    n_train, n_val, n_test = (ds.split("eth", s).num_scenes for s in ("train", "val", "test"))
    infer = 0.5 / min(E.INFER_SCENES, n_val)
    c_batches = min(math.ceil(n_train / c.batch_scenes), c.max_train_batches or n_train)
    expect = n_test * infer + 3 * (1 * 3.0 + 1 * infer) + c.epochs * (c_batches * 2.0
                                                                      + 1 * infer)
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
