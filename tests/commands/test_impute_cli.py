"""`t2fpv-bench impute`: the history error of imputers, trained ones included, per fold."""

from __future__ import annotations

import json

import numpy as np
import pytest

from t2fpv_bench import cli
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.imputers.linear import LinearImputer
from t2fpv_bench.metrics import history_error
from t2fpv_bench.pipeline import impute_history


def _impute(capsys, *args: str) -> tuple[int, str]:
    rc = cli.main(["impute", *args, "--no-progress"])
    return rc, capsys.readouterr().out


def test_linear_numbers_are_the_detection_rows_history_error(tiny_ds, capsys) -> None:
    rc, out = _impute(capsys, "--imputer", "linear", "--dataset", str(tiny_ds), "--folds",
                      "eth", "hotel", "--json")
    assert rc == 0
    result = json.loads(out)
    sd = Dataset.open(tiny_ds).split("hotel", "test")
    det = ~sd.arrays["is_ego"]
    hist = impute_history(sd, LinearImputer())
    expected = history_error(hist[det], sd.arrays["gt_hist"][det], sd.arrays["valid"][det])
    got = result["folds"]["hotel"]["final"]
    for key in ("all", "missing", "between"):
        assert got[key] == pytest.approx(expected[key])
    assert result["folds"]["hotel"]["num_det_rows"] == int(det.sum())
    assert result["average"]["folds"] == ["eth", "hotel"]
    rc, out = _impute(capsys, "--imputer", "linear", "--dataset", str(tiny_ds), "--folds", "eth",
                      "--format", "csv")
    assert out.splitlines()[0] == "fold,det rows,all,missing,before_first,between,after_last"


def test_naomi_trains_per_fold_then_comes_from_the_cache(tiny_ds, capsys) -> None:
    args = ("--imputer", "naomi", "--dataset", str(tiny_ds), "--folds", "zara1", "--profile",
            "smoke", "--json")
    rc, out = _impute(capsys, *args)
    first = json.loads(out)
    stage = first["folds"]["zara1"]["imputer_stage"]
    assert rc == 0 and stage["cached"] is False and len(stage["val_curve"]) == 2
    assert stage["dataset_hash"] == Dataset.open(tiny_ds).content_hash
    rc, out = _impute(capsys, *args)
    second = json.loads(out)
    assert second["folds"]["zara1"]["imputer_stage"]["cached"] is True
    assert second["folds"]["zara1"]["final"] == first["folds"]["zara1"]["final"]
    assert np.isfinite(second["folds"]["zara1"]["final"]["missing"])


def test_a_model_trained_on_another_dataset_is_refused(tiny_ds, capsys) -> None:
    from t2fpv_bench.raw import cache_root
    from t2fpv_bench.training.checkpoint import load_checkpoint, save_atomic

    args = ("--imputer", "naomi", "--dataset", str(tiny_ds), "--folds", "eth", "--profile",
            "smoke", "--json")
    assert _impute(capsys, *args)[0] == 0
    (model,) = cache_root().glob("imputers/*/model.pt")
    ck = load_checkpoint(model)
    save_atomic({**ck, "dataset_hash": "0" * 64}, model)
    rc = cli.main(["impute", *args, "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert f"{model}: this model was trained on dataset {'0' * 64}" in err[0]


def test_impute_prints_its_estimated_time_as_run_does(tiny_ds, capsys) -> None:
    rc = cli.main(["impute", "--imputer", "naomi", "--dataset", str(tiny_ds), "--folds", "eth",
                   "hotel", "--profile", "smoke", "--json"])
    cap = capsys.readouterr()
    assert rc == 0
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("estimated time: ")]
    assert len(lines) == 1 and "for 2 folds on this machine (cpu, 1 thread;" in lines[0]
    est = json.loads(cap.out)["estimate"]
    assert est["profile"] == "smoke" and sorted(est["per_fold_s"]) == ["eth", "hotel"]
    assert est["imputer_step_s"] > 0  # NAOMI's own training stage is counted
    assert est["estimated_s"] == pytest.approx(sum(est["per_fold_s"].values()))
    # without progress nothing is printed (and a non-paper profile is not estimated)
    rc = cli.main(["impute", "--imputer", "linear", "--dataset", str(tiny_ds), "--folds", "eth",
                   "--profile", "smoke", "--no-progress", "--json"])
    cap = capsys.readouterr()
    assert rc == 0 and "estimated time" not in cap.err
    assert json.loads(cap.out)["estimate"] is None


def test_out_keeps_the_per_point_errors_it_averaged(tiny_ds, tmp_path, capsys) -> None:
    # bugs: per-point errors, positions, ids or clusters of other rows than the numbers
    # printed (ego rows kept, rows misaligned); a finished fold redone; another configuration
    # mixed into the directory
    import os

    from t2fpv_bench.metrics import history_distances, history_positions, summarize_history
    from t2fpv_bench.reports.agents import CLUSTERS, row_clusters
    from t2fpv_bench.runs.impute_dir import read_impute_run

    out = tmp_path / "linear"
    args = ("--imputer", "linear", "--dataset", str(tiny_ds), "--out", str(out), "--json")
    rc, text = _impute(capsys, *args, "--folds", "eth", "hotel")
    assert rc == 0
    result = json.loads(text)
    run = read_impute_run(out)
    assert list(run.folds) == ["eth", "hotel"] and result["kept_folds"] == []
    for fold in ("eth", "hotel"):
        sd = Dataset.open(tiny_ds).split(fold, "test")
        det = ~sd.arrays["is_ego"]
        errors = run.errors(fold)
        for key, value in sd.agent_keys().items():
            np.testing.assert_array_equal(errors[key], value[det])
        np.testing.assert_array_equal(errors["position"],
                                      history_positions(sd.arrays["valid"][det]))
        hist = impute_history(sd, LinearImputer())
        np.testing.assert_allclose(errors["final"],
                                   history_distances(hist[det], sd.arrays["gt_hist"][det]))
        for unit in CLUSTERS:
            np.testing.assert_array_equal(errors[unit], row_clusters(sd)[unit][det])
        assert summarize_history(errors["final"], errors["position"]) == result["folds"][fold][
            "final"]
        assert result["folds"][fold]["errors"] == f"errors/{fold}.npz"
    stamp = os.stat(out / "errors" / "eth.npz").st_mtime_ns
    rc, text = _impute(capsys, *args, "--folds", "eth", "zara1")
    again = json.loads(text)
    assert rc == 0 and again["kept_folds"] == ["eth"] and list(again["folds"]) == ["eth", "zara1"]
    assert again["folds"]["eth"]["final"] == result["folds"]["eth"]["final"]
    assert os.stat(out / "errors" / "eth.npz").st_mtime_ns == stamp
    assert list(read_impute_run(out).folds) == ["eth", "hotel", "zara1"]
    rc = cli.main(["impute", "--imputer", "smooth", "--dataset", str(tiny_ds), "--out", str(out),
                   "--folds", "eth", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "holds a run with different settings" in err[0]


def test_impute_compare_pairs_two_impute_directories(tiny_ds, tmp_path, capsys) -> None:
    # bugs: the comparison reads other numbers than those impute printed; --interval-unit
    # not reaching the bootstrap
    results = {}
    for name in ("linear", "smooth"):
        rc, text = _impute(capsys, "--imputer", name, "--dataset", str(tiny_ds), "--out",
                           str(tmp_path / name), "--folds", "eth", "hotel", "--json")
        assert rc == 0
        results[name] = json.loads(text)
    rc = cli.main(["impute-compare", str(tmp_path / "linear"), str(tmp_path / "smooth"),
                   "--interval-unit", "pedestrian", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["unit"] == "pedestrian" and list(out["folds"]) == ["eth", "hotel"]
    for fold in ("eth", "hotel"):
        sd = Dataset.open(tiny_ds).split(fold, "test")
        a = sd.arrays
        rows = ~a["is_ego"] & ~a["valid"].all(axis=1)  # detection rows with a missing point
        pedestrians = np.unique(np.stack([a["file_index"][rows], a["agent_id"][rows]]), axis=1)
        missing = out["folds"][fold]["parts"]["missing"]
        assert out["folds"][fold]["clusters"] == pedestrians.shape[1]
        assert missing["a"] == pytest.approx(results["linear"]["folds"][fold]["final"]["missing"])
        assert missing["b"] == pytest.approx(results["smooth"]["folds"][fold]["final"]["missing"])
        assert missing["change"]["lo"] <= missing["change"]["mean"] <= missing["change"]["hi"]
    avg = out["average"]["parts"]["missing"]
    assert avg["a"] == pytest.approx(results["linear"]["average"]["final"]["missing"])
    rc = cli.main(["impute-compare", str(tmp_path / "linear"), str(tmp_path / "smooth")])
    text = capsys.readouterr().out
    assert rc == 0 and "B = smooth" in text and "A = linear" in text and "between" in text
