"""Weights files: a run writes one per fold, `predict --weights` and `run --weights` score it
without retraining (the run's own test predictions, bit for bit), and a file that does not fit
is refused in one line before anything is written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from t2fpv_bench import cli
from t2fpv_bench.predictions import read_predictions
from t2fpv_bench.training.checkpoint import load_checkpoint
from t2fpv_bench.weights import WEIGHTS_FORMAT, read_weights, save_weights
from tests import support as S

SUP = "tests.support"
TINY = f"{SUP}:TinyPredictor"


@pytest.fixture(scope="module")
def trained(tiny_ds, tmp_path_factory) -> Path:
    """A tiny smoke training run on fold eth (non-default predictor option noise=0.3)."""
    out = tmp_path_factory.mktemp("trained") / "run"
    rc = cli.main(["run", "--imputer", "linear", "--predictor", TINY, "--predictor-opt",
                   "noise=0.3", "--profile", "smoke", "--folds", "eth", "--dataset",
                   str(tiny_ds), "--out", str(out), "--no-progress", "--json"])
    assert rc == 0
    return out


def _predict(ds, out, *extra):
    return cli.main(["predict", "--imputer", "linear", "--predictor", TINY, "--dataset", str(ds),
                     "--out", str(out), *extra])


def test_a_run_writes_the_weights_it_tested(trained) -> None:
    record = json.loads((trained / "result.json").read_text())
    fold = record["folds"]["eth"]["training"]
    assert fold["trained"] and fold["weights_file"] == "weights/eth.pt"
    w = read_weights(trained / "weights" / "eth.pt")
    assert w.sha256 == fold["weights_sha256"] and w.fold == "eth"
    assert w.dataset_hash == record["dataset"]["content_hash"]
    assert w.source["best_epoch"] == record["folds"]["eth"]["best_epoch"]
    assert w.config("predictor") == {"noise": 0.3} and list(w.plugins) == ["predictor"]
    # the state of the selected epoch, as the training checkpoint holds it
    best = load_checkpoint(trained / "checkpoints" / "eth.pt")["best_state"]["predictor 'tiny'"]
    state = w.plugins["predictor"]["state"]
    assert set(state) == set(best)
    assert all(torch.equal(state[k], best[k]) for k in best)


def test_predict_with_a_runs_weights_gives_its_test_predictions(trained, tiny_ds, tmp_path,
                                                                capsys) -> None:
    out = tmp_path / "p.npz"
    assert _predict(tiny_ds, out, "--weights", str(trained / "weights"), "--seed", "1",
                    "--json") == 0
    summary = json.loads(capsys.readouterr().out)
    assert list(summary["agents"]) == ["eth"]  # the folds the weights cover
    mine, runs = read_predictions(out), read_predictions(trained / "predictions" / "eth.npz")
    np.testing.assert_array_equal(mine.pred, runs.pred)
    meta = mine.metadata
    assert meta["predictor"]["config"] == {"noise": 0.3}
    assert meta["weights"]["eth"]["sha256"] == read_weights(trained / "weights/eth.pt").sha256
    assert meta["weights"]["eth"]["file"] == "eth.pt"


def test_run_weights_scores_without_training(trained, tiny_ds, tmp_path, capsys) -> None:
    out = tmp_path / "again"
    rc = cli.main(["run", "--imputer", "linear", "--predictor", TINY, "--weights",
                   str(trained / "weights" / "eth.pt"), "--dataset", str(tiny_ds), "--out",
                   str(out), "--no-progress", "--json"])
    assert rc == 0
    record = json.loads(capsys.readouterr().out)
    before = json.loads((trained / "result.json").read_text())
    assert list(record["folds"]) == ["eth"]
    assert record["folds"]["eth"]["test"] == before["folds"]["eth"]["test"]
    assert record["plugin_config"]["predictor"] == {"noise": 0.3}
    stage = record["folds"]["eth"]["training"]
    assert stage["trained"] is False and stage["eval_only"] is True
    assert stage["weights"]["sha256"] == before["folds"]["eth"]["training"]["weights_sha256"]
    assert record["training"]["eval_only"] is True
    assert not (out / "checkpoints").exists() and not (out / "weights").exists()


def test_eval_only_without_weights_tests_the_untrained_model(tiny_ds, tmp_path,
                                                             monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "--imputer", "linear", "--predictor", TINY, "--eval-only",
                     "--folds", "eth", "--profile", "smoke", "--dataset", str(tiny_ds),
                     "--no-progress", "--json"]) == 0
    run_dir = tmp_path / "runs" / "linear-none-tiny-eval-seed1"
    record = json.loads((run_dir / "result.json").read_text())
    assert record["folds"]["eth"]["training"] == {"trained": False, "eval_only": True,
                                                  "weights": None}
    assert record["folds"]["eth"]["best_epoch"] is None


def _bad_state_file(trained: Path, tmp: Path) -> Path:
    model = S.TinyPredictor(noise=0.3)
    model.gain = torch.nn.Parameter(torch.ones(13))  # a state of another shape
    return save_weights(tmp / "shape.pt", {"predictor": model}, "eth")


def _corrector_file(trained: Path, tmp: Path) -> Path:
    return save_weights(tmp / "corr.pt", {"predictor": S.TinyPredictor(noise=0.3),
                                          "corrector": S.TinyCorrector()}, "eth")


def _bare_state_dict(trained: Path, tmp: Path) -> Path:
    torch.save(S.TinyPredictor().state_dict(), tmp / "bare.pt")
    return tmp / "bare.pt"


def _garbage(trained: Path, tmp: Path) -> Path:
    (tmp / "junk.pt").write_bytes(b"not a torch file\n" * 4)
    return tmp / "junk.pt"


def _newer(trained: Path, tmp: Path) -> Path:
    obj = torch.load(trained / "weights" / "eth.pt", weights_only=True)
    obj["format_version"] = 2
    torch.save(obj, tmp / "v2.pt")
    return tmp / "v2.pt"


@pytest.mark.parametrize(("make", "extra", "needle"), [
    (lambda t, d: d / "missing.pt", [], "no such weights file"),
    (_garbage, [], "not a readable weights file"),
    (_bare_state_dict, [], f"not a {WEIGHTS_FORMAT} file"),
    (_newer, [], "format_version 2, expected 1"),
    (_bad_state_file, [], "state does not fit the plugin as configured (other shape gain)"),
    (_corrector_file, [], "the combination has no corrector"),
    (lambda t, d: t / "weights" / "eth.pt", ["--folds", "hotel"],
     "trained on fold eth, so it cannot be scored on fold hotel"),
    (lambda t, d: t / "weights", ["--folds", "eth", "zara1"], "no weights for fold zara1"),
    (lambda t, d: t / "weights" / "eth.pt", ["--predictor", f"{SUP}:SlowPredictor"],
     "holds weights of predictor 'tiny', not of 'slow'"),
    (None, [], "is trainable (a torch module) and needs trained weights: pass --weights"),
], ids=["missing", "garbage", "bare-state-dict", "newer-format", "other-shape",
        "extra-corrector", "other-fold", "dir-without-fold", "other-plugin", "no-weights"])
def test_predict_refuses_weights_that_do_not_fit_in_one_line(trained, tiny_ds, tmp_path,
                                                             capsys, make, extra,
                                                             needle) -> None:
    out = tmp_path / "p.npz"
    weights = [] if make is None else ["--weights", str(make(trained, tmp_path))]
    rc = _predict(tiny_ds, out, *weights, *extra)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert needle in err[0]
    assert not out.exists()


def test_run_refuses_misfitting_weights_before_writing(trained, tiny_ds, tmp_path,
                                                       capsys) -> None:
    out = tmp_path / "r"
    for extra, needle in ((["--predictor-opt", "noise=0.5"], "saved with noise=0.3"),
                          (["--folds", "zara2"], "cannot be scored on fold zara2")):
        rc = cli.main(["run", "--imputer", "linear", "--predictor", TINY, "--weights",
                       str(trained / "weights" / "eth.pt"), "--dataset", str(tiny_ds),
                       "--out", str(out), "--no-progress", *extra])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and needle in err[0], err
        assert not out.exists()


def test_every_trained_plugin_round_trips_through_its_weights(tiny_ds, tmp_path,
                                                              capsys) -> None:
    plugins = ["--imputer", f"{SUP}:TinyTrainableImputer", "--corrector",
               f"{SUP}:TinyCorrector", "--predictor", TINY]
    run_dir = tmp_path / "run"
    assert cli.main(["run", *plugins, "--profile", "smoke", "--folds", "hotel", "--dataset",
                     str(tiny_ds), "--out", str(run_dir), "--no-progress", "--json"]) == 0
    capsys.readouterr()
    w = read_weights(run_dir / "weights" / "hotel.pt")
    assert sorted(w.plugins) == ["corrector", "imputer", "predictor"]
    out = tmp_path / "p.npz"
    assert cli.main(["predict", *plugins, "--weights", str(run_dir / "weights"), "--seed", "1",
                     "--dataset", str(tiny_ds), "--out", str(out)]) == 0
    np.testing.assert_array_equal(read_predictions(out).pred,
                                  read_predictions(run_dir / "predictions" / "hotel.npz").pred)
    # a combination without the corrector it was trained with is refused
    rc = cli.main(["predict", *plugins[:2], *plugins[4:], "--weights",
                   str(run_dir / "weights"), "--dataset", str(tiny_ds), "--out", str(out),
                   "--force"])
    assert rc == 2 and "has no corrector" in capsys.readouterr().err
    # nor one with another imputer than the one the weights hold (not silently dropped)
    rc = cli.main(["predict", "--imputer", "linear", *plugins[2:], "--weights",
                   str(run_dir / "weights"), "--dataset", str(tiny_ds), "--out", str(out),
                   "--force"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "holds weights of imputer 'tinyimp', not of 'linear'" in err[0]


def test_other_weights_into_the_same_run_directory_rescore_the_fold(trained, tiny_ds,
                                                                    tmp_path, capsys) -> None:
    out = tmp_path / "r"
    args = ["run", "--imputer", "linear", "--predictor", TINY, "--dataset", str(tiny_ds),
            "--out", str(out), "--no-progress", "--json", "--weights"]
    assert cli.main([*args, str(trained / "weights" / "eth.pt")]) == 0
    first = json.loads(capsys.readouterr().out)["folds"]["eth"]
    other = S.TinyPredictor(noise=0.3)
    with torch.no_grad():
        other.gain.fill_(2.0)
    save_weights(tmp_path / "other.pt", {"predictor": other}, "eth")
    assert cli.main([*args, str(tmp_path / "other.pt")]) == 0
    second = json.loads(capsys.readouterr().out)["folds"]["eth"]
    assert second["training"]["weights"]["sha256"] == read_weights(tmp_path / "other.pt").sha256
    assert second["test"]["min_ade"] != first["test"]["min_ade"]


def test_the_same_weights_give_the_same_bytes(tmp_path) -> None:
    torch.manual_seed(0)
    model = S.TinyPredictor(noise=0.3)
    a = save_weights(tmp_path / "a" / "eth.pt", {"predictor": model}, "eth", "ab" * 32)
    b = save_weights(tmp_path / "b" / "other-name.pt", {"predictor": model}, "eth", "ab" * 32)
    assert a.read_bytes() == b.read_bytes()
    assert read_weights(a).sha256 == read_weights(b).sha256
