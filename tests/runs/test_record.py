"""Typed run records: written and read back through the JSON Schema, the offending field named;
schema 1 records still read; the config is never modified; plugin options are checked and
recorded."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.runs import (
    RecordError,
    RunConfig,
    RunError,
    RunRecord,
    parse_options,
    read_record,
    run,
)
from t2fpv_bench.runs.record import validate_record

SUP = "tests.support"


@pytest.fixture(scope="module")
def record(tiny_ds: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("rec") / "run"
    config = RunConfig(imputer="linear", predictor=f"{SUP}:TinyPredictor",
                       predictor_options={"noise": 0.2}, profile="smoke", folds=("eth",),
                       dataset=tiny_ds, out=out, progress=False)
    frozen = copy.deepcopy(config)
    rec = run(config)
    assert config == frozen  # run() leaves its config alone
    return rec, out


def test_record_round_trips_through_the_schema(record) -> None:
    rec, out = record
    back = read_record(out / "result.json")
    assert isinstance(back, RunRecord) and back.to_dict() == rec
    assert rec["plugin_options"]["predictor"] == {"noise": 0.2}
    assert rec["plugin_config"]["predictor"]["noise"] == 0.2
    assert rec["device"] == "cpu" and rec["environment"]["device"] == "cpu"
    assert rec["run"].startswith("linear-none-tiny_")  # non-default options: name + hash


def test_a_bad_record_is_refused_naming_the_field(record, tmp_path: Path) -> None:
    rec, _ = record
    bad = json.loads(json.dumps(rec))
    bad["folds"]["eth"]["test"]["min_ade"] = "low"
    path = tmp_path / "result.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(RecordError, match=r"field folds/eth/test/min_ade: 'low' is not of type"):
        read_record(path)
    bad = json.loads(json.dumps(rec))
    del bad["dataset"]["content_hash"]
    with pytest.raises(RecordError, match="field dataset: 'content_hash' is a required"):
        validate_record(bad, "x")
    # a seed no run can have (the runner refuses it) is no record either
    with pytest.raises(RecordError, match="field seed: -1 is less than the minimum of 0"):
        validate_record({**rec, "seed": -1}, "x")
    path.write_text(json.dumps({**rec, "schema_version": 9}))
    with pytest.raises(RecordError, match="schema_version is 9, expected one of 1, 2"):
        read_record(path)


def test_schema_1_records_still_read(record, tmp_path: Path) -> None:
    rec, _ = record
    old = json.loads(json.dumps(rec))
    old["schema_version"] = 1
    for key in ("plugin_options", "device", "estimate"):
        old.pop(key)
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    back = read_record(path)
    assert back.schema_version == 1 and back.device == "cpu" and back.plugin_options == {}
    assert back.folds["eth"].test == rec["folds"]["eth"]["test"]


def test_unknown_plugin_option_is_refused_before_any_work(tiny_ds: Path, tmp_path: Path,
                                                          capsys) -> None:
    rc = cli.main(["run", "--imputer", "linear", "--predictor", f"{SUP}:TinyPredictor",
                   "--predictor-opt", "depth=3", "--dataset", str(tiny_ds), "--profile",
                   "smoke", "--out", str(tmp_path / "r"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "predictor 'tiny' takes no option depth (its options: noise)" in err[0]
    assert not (tmp_path / "r").exists()


def test_parse_options() -> None:
    assert parse_options(["a=3", "b=0.5", "c=true", "d=gaussian", "e=null", "f=[1, 2]"],
                         "--x") == {"a": 3, "b": 0.5, "c": True, "d": "gaussian", "e": None,
                                    "f": [1, 2]}
    with pytest.raises(RunError, match="--x 'nokey': expected key=value"):
        parse_options(["nokey"], "--x")
    with pytest.raises(RunError, match="--x a given twice"):
        parse_options(["a=1", "a=2"], "--x")
