"""What the runner writes and trusts: ``write_record`` refuses a record that fails the schema
(nothing written, an existing record untouched), and a rerun recomputes a finished fold whose
predictions file no longer matches its recorded sha256."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from t2fpv_bench.raw import sha256_file
from t2fpv_bench.runs import RecordError, RunConfig, read_record, run
from t2fpv_bench.runs.record import write_record

SUP = "tests.support"


@pytest.fixture(scope="module")
def finished(tiny_ds: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[RunConfig, Path]:
    out = tmp_path_factory.mktemp("w") / "run"
    config = RunConfig(imputer="linear", predictor=f"{SUP}:TinyPredictor", profile="smoke",
                       folds=("eth",), dataset=tiny_ds, out=out, progress=False)
    run(config)
    return config, out


def test_write_record_refuses_a_record_that_fails_the_schema(finished, tmp_path: Path):
    _, out = finished
    good = read_record(out / "result.json")
    target = tmp_path / "result.json"
    write_record(good, target)
    before = target.read_bytes()
    assert json.loads(before) == good.to_dict()
    bad = read_record(out / "result.json")
    bad.training["lr"] = 0.0  # the schema wants lr > 0
    with pytest.raises(RecordError, match="training/lr"):
        write_record(bad, target)
    assert target.read_bytes() == before  # the old record stays
    with pytest.raises(RecordError, match="training/lr"):
        write_record(bad, tmp_path / "new.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]  # no temp file left


def test_rerun_recomputes_a_fold_whose_predictions_changed(finished):
    config, out = finished
    pred, fold_json = out / "predictions" / "eth.npz", out / "folds" / "eth.json"
    recorded = json.loads(fold_json.read_text())["predictions_sha256"]
    assert sha256_file(pred) == recorded
    original = pred.read_bytes()
    rec = run(config)  # intact: the fold is taken as it is
    assert json.loads(fold_json.read_text())["predictions_sha256"] == recorded
    stamp = fold_json.stat().st_mtime_ns
    pred.write_bytes(original[:-1] + bytes([original[-1] ^ 1]))  # one bit changed
    again = run(config)
    assert fold_json.stat().st_mtime_ns != stamp  # the fold ran again
    assert pred.read_bytes() == original  # deterministic: the same predictions back
    assert sha256_file(pred) == recorded
    assert again["folds"]["eth"]["test"] == rec["folds"]["eth"]["test"]
