"""The benchmark runner: record contents, model selection, plugin failures, no ground truth at
inference, the trainable-imputer stage and its cache, resume of finished folds, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from t2fpv_bench import cli
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.metrics import fold_average, history_error, min_ade_fde, summarize
from t2fpv_bench.pipeline import impute_history, run_inference
from t2fpv_bench.runs import RunConfig, RunError, run
from t2fpv_bench.runs.plugins import config_hash
from t2fpv_bench.training.checkpoint import load_checkpoint
from t2fpv_bench.training.loop import TrainingFailed
from t2fpv_bench.training.profiles import Profile
from tests import support as S

SUP = "tests.support"


def _run(ds: Path, out: Path | None, predictor: str, **kw: object) -> dict:
    cfg = RunConfig(imputer=kw.pop("imputer", "linear"), predictor=predictor, dataset=ds,
                    out=out, profile=kw.pop("profile", "smoke"),
                    folds=kw.pop("folds", ["eth"]), progress=False, **kw)
    return run(cfg)


def test_record_holds_provenance_profile_and_fold_numbers(tiny_ds, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rec = _run(tiny_ds, None, f"{SUP}:TinyPredictor", corrector=f"{SUP}:TinyCorrector",
               folds=["eth", "hotel"])
    run_dir = tmp_path / "runs" / "linear-tinycorr-tiny-smoke-seed1"
    assert json.loads((run_dir / "result.json").read_text()) == json.loads(json.dumps(rec))
    assert rec["schema_version"] == 2 and rec["status"] == "complete"
    assert rec["profile"]["name"] == "smoke" and rec["profile"]["epochs"] == 2
    assert rec["plugins"]["predictor"]["origin"] == f"{SUP}:TinyPredictor"
    assert rec["plugins"]["imputer"]["name"] == "linear"
    assert rec["plugin_config"]["corrector"] == {"mode": "faithful"}
    ds = Dataset.open(tiny_ds)
    assert rec["dataset"]["content_hash"] == ds.content_hash
    assert rec["dataset"]["source"] == "bev"
    t = rec["training"]
    assert (t["optimizer"], t["weight_decay"], t["grad_clip_norm"], t["batch_scenes"]) == (
        "AdamW", 0.01, 10.0, 32)
    assert t["lr"] == S.TinyPredictor.training_spec.lr  # the plugin's declared reference lr
    assert rec["seed"] == 1 and rec["environment"]["threads"] == 1
    assert set(rec["code"]) == {"package_version", "git_commit", "git_dirty"}
    for fold in ("eth", "hotel"):
        f = rec["folds"][fold]
        test = ds.split(fold, "test")
        assert f["num_agents"] == test.num_agents  # the test split is scored completely
        assert len(f["training"]["epochs"]) == 2
        logged = [e["val_score"] for e in f["training"]["epochs"]]
        assert f["best_epoch"] == 1 + int(np.argmin(logged))
        assert set(f["training"]["epochs"][0]["train_losses"]) == {
            "corrector 'tinycorr'", "predictor 'tiny'"}
        # the record's numbers are those of the stored predictions
        with np.load(run_dir / f["predictions"], allow_pickle=False) as npz:
            pred = npz["pred"]
        assert pred.shape == (test.num_agents, 20, 12, 2)
        ade, fde = min_ade_fde(pred, test.arrays["gt_fut"])
        valid = test.arrays["valid"]
        expect = summarize(ade, fde, test.arrays["is_ego"], 1 - valid.mean(axis=1))
        assert f["test"] == json.loads(json.dumps(expect))
        # history error before / after the corrector
        assert f["history_error"]["imputed"] == history_error(
            impute_history(test, _linear()), test.arrays["gt_hist"], valid)
    assert rec["average"]["min_ade"] == fold_average(
        {k: v["test"] for k, v in rec["folds"].items()})["min_ade"]
    assert rec["average"]["all_folds"] is False


def _linear():
    from t2fpv_bench.imputers.linear import LinearImputer

    return LinearImputer()


def test_evaluate_reproduces_the_record(tiny_ds, tmp_path, capsys):
    rec = _run(tiny_ds, tmp_path / "r", f"{SUP}:TinyPredictor", folds=["eth", "zara1"])
    for fold in ("eth", "zara1"):
        capsys.readouterr()
        rc = cli.main(["evaluate", str(tmp_path / "r" / rec["folds"][fold]["predictions"]),
                       "--dataset", str(tiny_ds), "--json"])
        assert rc == 0
        out = json.loads(capsys.readouterr().out)
        assert out["folds"][fold] == rec["folds"][fold]["test"]


def test_best_epoch_is_selected_and_tested(tiny_ds, tmp_path):
    prof = Profile("sched4", epochs=4, max_train_batches=1, max_val_scenes=16,
                   imputer_epochs=1, description="test")
    rec = _run(tiny_ds, tmp_path / "r", f"{SUP}:ScheduledPredictor", profile=prof)
    f = rec["folds"]["eth"]
    scores = [e["val_score"] for e in f["training"]["epochs"]]
    assert f["best_epoch"] == 2 and int(np.argmin(scores)) == 1  # offset 0.0 at epoch 2
    assert rec["profile"]["name"] == "sched4"
    # the test numbers are those of epoch 2's weights, not the last epoch's
    ck = load_checkpoint(tmp_path / "r" / "checkpoints" / "eth.pt")
    assert ck["epoch"] == 4
    model = S.ScheduledPredictor()
    model.load_state_dict(ck["best_state"]["predictor 'scheduled'"])
    assert float(model.offset) == 0.0
    test = Dataset.open(tiny_ds).split("eth", "test")
    pred = run_inference(test, _linear(), model, k=20, seed=1)
    ade, _ = min_ade_fde(pred, test.arrays["gt_fut"])
    assert f["test"]["min_ade"] == float(ade.mean())
    last = S.ScheduledPredictor()
    last.load_state_dict(ck["modules"]["predictor 'scheduled'"])
    assert float(last.offset) == 2.5


def test_nan_loss_stops_with_plugin_fold_epoch_and_keeps_finished_folds(tiny_ds, tmp_path,
                                                                        capsys):
    S.NaNPredictor.calls = 0
    S.NaNPredictor.fail_at = 4  # smoke: 1 batch x 2 epochs per fold -> hotel, epoch 2
    out = tmp_path / "r"
    rc = cli.main(["run", "--imputer", "linear", "--predictor", f"{SUP}:NaNPredictor",
                   "--profile", "smoke", "--folds", "eth", "hotel", "zara1",
                   "--dataset", str(tiny_ds), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1, err
    assert "predictor 'nanpred'" in err[0] and "non-finite loss" in err[0]
    assert "fold hotel, epoch 2" in err[0]
    rec = json.loads((out / "result.json").read_text())
    assert rec["status"] == "failed" and "fold hotel, epoch 2" in rec["error"]
    assert list(rec["folds"]) == ["eth"]
    assert (out / "predictions" / "eth.npz").is_file()
    assert not (out / "predictions" / "hotel.npz").exists()


def test_raising_plugin_is_named(tiny_ds, tmp_path):
    with pytest.raises(TrainingFailed) as info:
        _run(tiny_ds, tmp_path / "r", f"{SUP}:RaisingPredictor")
    msg = str(info.value)
    assert "'raiser'" in msg and "boom in predict" in msg
    assert "fold eth, epoch 1" in msg


def test_plugin_raising_in_loss_is_named(tiny_ds, tmp_path):
    with pytest.raises(TrainingFailed) as info:
        _run(tiny_ds, tmp_path / "r", f"{SUP}:LossRaisingPredictor", folds=["zara2"])
    assert str(info.value) == ("predictor 'lossraiser' raised ValueError: bad shapes in loss "
                               "(fold zara2, epoch 1)")


def test_no_ground_truth_reaches_a_plugin_at_inference(tiny_ds, tmp_path):
    S.SPY_LOG.clear()
    _run(tiny_ds, tmp_path / "r", f"{SUP}:SpyPredictor", imputer=f"{SUP}:SpyImputer",
         corrector=f"{SUP}:SpyCorrector")
    inference = [e for e in S.SPY_LOG if e[1] in ("impute", "correct", "predict")]
    training = [e for e in S.SPY_LOG if e[1] == "loss"]
    assert {e[0] for e in inference} == {"imputer", "corrector", "predictor"}
    assert all(cls == "SceneBatch" and not leaked for _, _, cls, leaked in inference)
    # the spy does see ground truth where it is allowed: in the training losses
    assert {e[0] for e in training} == {"imputer", "corrector", "predictor"}
    assert all(cls == "TrainingBatch" and leaked for _, _, cls, leaked in training)


def test_trainable_imputer_stage_is_cached_across_predictors(tiny_ds, tmp_path):
    S.TinyTrainableImputer.loss_calls = 0
    imp = f"{SUP}:TinyTrainableImputer"
    first = _run(tiny_ds, tmp_path / "a", f"{SUP}:TinyPredictor", imputer=imp)
    calls = S.TinyTrainableImputer.loss_calls
    stage = first["folds"]["eth"]["imputer_stage"]
    assert calls == 2 and stage["cached"] is False  # smoke: 2 imputer epochs of 1 batch
    assert len(stage["epochs"]) == 2 and stage["best_epoch"] in (1, 2)
    assert (tmp_path / "cache" / "imputers" / stage["cache_key"] / "model.pt").is_file()
    second = _run(tiny_ds, tmp_path / "b", f"{SUP}:ConstantVelocity", imputer=imp)
    again = second["folds"]["eth"]["imputer_stage"]
    assert S.TinyTrainableImputer.loss_calls == calls  # not trained again
    assert again["cached"] is True and again["cache_key"] == stage["cache_key"]
    assert (second["folds"]["eth"]["history_error"]
            == first["folds"]["eth"]["history_error"])
    # the trained imputer differs from the untrained one (the stage did something)
    untrained = history_error(
        impute_history(Dataset.open(tiny_ds).split("eth", "test"), S.TinyTrainableImputer()),
        *[Dataset.open(tiny_ds).split("eth", "test").arrays[k] for k in ("gt_hist", "valid")])
    assert first["folds"]["eth"]["history_error"]["imputed"]["missing"] != untrained["missing"]
    # another seed is another cache entry
    third = _run(tiny_ds, tmp_path / "c", f"{SUP}:ConstantVelocity", imputer=imp, seed=2)
    assert third["folds"]["eth"]["imputer_stage"]["cached"] is False


def test_non_trainable_predictor_is_only_tested(tiny_ds, tmp_path):
    rec = _run(tiny_ds, tmp_path / "r", f"{SUP}:ConstantVelocity")
    f = rec["folds"]["eth"]
    assert f["best_epoch"] is None and f["training"] == {"trained": False}
    assert not (tmp_path / "r" / "checkpoints").exists()
    test = Dataset.open(tiny_ds).split("eth", "test")
    hist = impute_history(test, _linear())
    vel = hist[:, -1] - hist[:, -2]
    fut = hist[:, -1, None] + vel[:, None] * np.arange(1, 13)[None, :, None]
    ade = np.linalg.norm(fut - test.arrays["gt_fut"], axis=-1).mean(axis=1)
    assert f["test"]["min_ade"] == pytest.approx(float(ade.mean()), rel=1e-6)


def test_rerun_reuses_finished_folds_and_refuses_other_settings(tiny_ds, tmp_path):
    out = tmp_path / "r"
    first = _run(tiny_ds, out, f"{SUP}:TinyPredictor")
    stamp = (out / "folds" / "eth.json").stat().st_mtime_ns
    again = _run(tiny_ds, out, f"{SUP}:TinyPredictor", folds=["eth", "hotel"])
    assert (out / "folds" / "eth.json").stat().st_mtime_ns == stamp
    assert again["folds"]["eth"] == first["folds"]["eth"]
    assert list(again["folds"]) == ["eth", "hotel"]
    with pytest.raises(RunError, match="different settings"):
        _run(tiny_ds, out, f"{SUP}:TinyPredictor", seed=3)


def test_same_seed_same_numbers_other_seed_other_numbers(tiny_ds, tmp_path):
    a = _run(tiny_ds, tmp_path / "a", f"{SUP}:TinyPredictor", corrector=f"{SUP}:TinyCorrector")
    b = _run(tiny_ds, tmp_path / "b", f"{SUP}:TinyPredictor", corrector=f"{SUP}:TinyCorrector")
    c = _run(tiny_ds, tmp_path / "c", f"{SUP}:TinyPredictor", corrector=f"{SUP}:TinyCorrector",
             seed=2)
    assert a["folds"]["eth"]["test"] == b["folds"]["eth"]["test"]
    assert a["folds"]["eth"]["training"]["epochs"][1]["train_loss"] == (
        b["folds"]["eth"]["training"]["epochs"][1]["train_loss"])
    assert a["folds"]["eth"]["test"]["min_ade"] != c["folds"]["eth"]["test"]["min_ade"]
    assert (tmp_path / "a" / "predictions" / "eth.npz").read_bytes() != b"" and np.array_equal(
        np.load(tmp_path / "a" / "predictions" / "eth.npz")["pred"],
        np.load(tmp_path / "b" / "predictions" / "eth.npz")["pred"])


def test_e2e_mode_lets_predictor_gradient_reach_the_corrector(tiny_ds, tmp_path):
    faithful = _run(tiny_ds, tmp_path / "f", f"{SUP}:TinyPredictor",
                    corrector=f"{SUP}:TinyCorrector", corrector_options={"mode": "faithful"})
    e2e = _run(tiny_ds, tmp_path / "e", f"{SUP}:TinyPredictor",
               corrector=f"{SUP}:TinyCorrector", corrector_options={"mode": "e2e"})
    # identity: name + hash of a non-default configuration; the default config keeps the name
    assert faithful["run"] == "linear-tinycorr-tiny-smoke-seed1"
    token = "tinycorr_" + config_hash(e2e["plugin_config"]["corrector"])
    assert e2e["run"] == f"linear-{token}-tiny-smoke-seed1"
    ck_f = load_checkpoint(tmp_path / "f" / "checkpoints" / "eth.pt")
    ck_e = load_checkpoint(tmp_path / "e" / "checkpoints" / "eth.pt")
    off_f = ck_f["modules"]["corrector 'tinycorr'"]["offset"]
    off_e = ck_e["modules"]["corrector 'tinycorr'"]["offset"]
    assert not torch.equal(off_f, off_e)
    assert faithful["plugin_config"]["corrector"] == {"mode": "faithful"}


def test_bad_fold_and_bad_corrector_option_are_clear(tiny_ds, tmp_path):
    with pytest.raises(RunError, match="unknown fold"):
        _run(tiny_ds, tmp_path / "r", f"{SUP}:TinyPredictor", folds=["mars"])
    with pytest.raises(RunError, match="takes no option depth"):
        _run(tiny_ds, tmp_path / "r", f"{SUP}:TinyPredictor",
             corrector=f"{SUP}:TinyCorrector", corrector_options={"depth": 3})


def test_default_dataset_key_follows_builder_parameters(raw_dir, monkeypatch) -> None:
    """A change of any builder parameter gives a new cache key, so a stale dataset is never
    reused."""
    from t2fpv_bench.dataset import build
    from t2fpv_bench.dataset import cache as runner

    before = runner.default_dataset_key(raw_dir)
    assert before == runner.default_dataset_key(raw_dir)
    real = build.build_params

    def changed(source, params, *args, **kwargs):
        out = real(source, params, *args, **kwargs)
        out["perception"] = {**out["perception"], "p_detect_max": 0.5}
        return out

    monkeypatch.setattr(build, "build_params", changed)
    assert runner.default_dataset_key(raw_dir) != before


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(root.rglob("*"))}


def _cli_run(*extra: str) -> list[str]:
    return ["run", "--imputer", "linear", "--predictor", f"{SUP}:TinyPredictor", "--profile",
            "smoke", "--folds", "eth", "--no-progress", *extra]


def test_a_run_failing_before_any_work_leaves_nothing(tmp_path, monkeypatch, capsys):
    """Bug: a run that failed before any work (missing --dataset, no raw data) left
    ``runs/<name>/.lock`` behind."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("T2FPV_BENCH_RAW", str(tmp_path / "no-raw"))
    for extra in (["--dataset", str(tmp_path / "missing")], []):
        rc = cli.main(_cli_run(*extra))
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1, err
        assert list(tmp_path.iterdir()) == []


def test_ctrl_c_before_any_work_leaves_nothing_and_keeps_a_given_directory(
        tiny_ds, tmp_path, monkeypatch, capsys):
    """Bug: Ctrl-C during the default build left the run directory with its lock file; a
    directory the user made beforehand is kept (empty), never removed."""
    import t2fpv_bench.dataset.cache as cache

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cache, "open_dataset", interrupted)
    monkeypatch.chdir(tmp_path)
    assert cli.main(_cli_run()) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["t2fpv-bench: interrupted"]
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "mine").mkdir()
    assert cli.main(_cli_run("--out", "mine/r")) == 130
    assert _tree(tmp_path) == {"mine": b"<dir>"}


def test_the_corrected_command_takes_over_a_failed_run(tiny_ds, tmp_path, capsys):
    """Bug: a run that failed in its first fold left ``run.json``, so the corrected command
    (another lr) into the same directory was refused as "a run with different settings"."""
    S.NaNPredictor.calls, S.NaNPredictor.fail_at = 0, 2  # epoch 2 of the first fold
    out = tmp_path / "r"
    argv = ["run", "--imputer", "linear", "--profile", "smoke", "--folds", "eth",
            "--dataset", str(tiny_ds), "--out", str(out), "--no-progress"]
    assert cli.main([*argv, "--predictor", f"{SUP}:NaNPredictor"]) == 2
    capsys.readouterr()
    assert json.loads((out / "result.json").read_text())["status"] == "failed"
    assert (out / "checkpoints" / "eth.pt").is_file()
    S.NaNPredictor.calls, S.NaNPredictor.fail_at = 0, 10**9
    assert cli.main([*argv, "--predictor", f"{SUP}:NaNPredictor", "--lr", "0.01",
                     "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["status"] == "complete" and record["training"]["lr"] == 0.01
    assert json.loads((out / "run.json").read_text())["training"]["lr"] == 0.01


def test_refusal_names_the_differing_settings_and_keeps_the_run(tiny_ds, tmp_path, capsys):
    """Bug: the refusal said "(plugins, options, profile, seed or dataset)" whatever differed,
    also when only the lr (or the device) did."""
    out = tmp_path / "r"
    base = ["--dataset", str(tiny_ds), "--out", str(out)]
    assert cli.main(_cli_run(*base)) == 0
    capsys.readouterr()
    before = _tree(out)
    assert cli.main(_cli_run(*base, "--lr", "0.5")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"t2fpv-bench: error: {out} holds a run with different settings "
                   "(training.lr: 0.05 there, 0.5 now); pass another --out or remove that "
                   "directory"]
    assert _tree(out) == before


def test_setting_differences_name_every_differing_leaf():
    from t2fpv_bench.runs.identity import setting_differences

    old = {"seed": 1, "device": "cuda", "training": {"lr": 0.1, "epochs": 2}, "gone": 1}
    new = {"seed": 1, "device": "cpu", "training": {"lr": 0.2, "epochs": 2}}
    assert setting_differences(old, new) == ["device: 'cuda' there, 'cpu' now",
                                             "training.lr: 0.1 there, 0.2 now",
                                             "gone: 1 there, None now"]
    assert setting_differences(new, new) == []


def test_run_lock_is_removed_and_won_again(tmp_path):
    """Bug: the lock file outlived its run; a lock on an unlinked file would let two runs in."""
    from t2fpv_bench.runs.lock import LOCK_NAME, run_lock

    run_dir = tmp_path / "a" / "b"
    with run_lock(run_dir):
        assert (run_dir / LOCK_NAME).is_file()
        with pytest.raises(RunError, match="in use by another"), run_lock(run_dir):
            pass
        (run_dir / "kept.txt").write_text("x")
    assert _tree(tmp_path) == {"a": b"<dir>", "a/b": b"<dir>", "a/b/kept.txt": b"x"}
    with run_lock(run_dir):
        with pytest.raises(RunError, match="in use by another"), run_lock(run_dir):
            pass
    assert not (run_dir / LOCK_NAME).exists()
