"""Submissions: a predictions file scored by the harness (min over K taken here), written with
its sha256, verified against its entry; run records as entries; bad entries refused naming the
field; predictions never unpickled."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.errors import OutputError, SubmissionError
from t2fpv_bench.evaluation import evaluate
from t2fpv_bench.predictions import write_predictions
from t2fpv_bench.raw import sha256_file
from t2fpv_bench.training.profiles import PROFILES
from t2fpv_bench.reports.submissions import (
    EntryError,
    load_entries,
    parse_meta,
    read_entry,
    record_entry,
    score_submission,
    slug,
    verify_entry,
    write_entry,
)
from tests.reports.support import make_predictions


def _external(ds: Dataset, tmp: Path, err: float = 0.5, folds=("eth", "hotel")) -> Path:
    keys: dict[str, list] = {k: [] for k in ("raw_file", "window_start", "ego_id", "agent_id")}
    preds = []
    for f in folds:
        sd = ds.split(f, "test")
        for k, v in sd.agent_keys().items():
            keys[k].append(v)
        preds.append(make_predictions(sd, np.full(sd.num_agents, err), seed=3))
    path = tmp / "pred.npz"
    write_predictions(path, {k: np.concatenate(v) for k, v in keys.items()},
                      np.concatenate(preds))
    return path


def test_submit_scores_with_the_harness_min_over_k(tiny_report_ds, tmp_path) -> None:
    ds = Dataset.open(tiny_report_ds)
    pred = _external(ds, tmp_path, err=0.5)
    entry = score_submission(pred, ds, "mine", {"paper": "x"})
    # sample 0 is 0.5 m off at every step, the other 19 are further: min over K is 0.5
    assert entry["folds"]["eth"]["min_ade"] == pytest.approx(0.5, abs=1e-5)
    assert entry["average"]["min_ade"] == pytest.approx(0.5, abs=1e-5)
    want = evaluate(pred, ds)
    assert entry["folds"]["hotel"]["min_fde"] == want["folds"]["hotel"]["min_fde"]
    assert entry["predictions"]["sha256"] == sha256_file(pred)
    assert entry["dataset"]["content_hash"] == ds.content_hash
    assert entry["profile"] == "paper" and entry["meta"] == {"paper": "x"}
    assert entry["profile_definition"] == PROFILES["paper"].to_dict()
    assert entry["dataset"]["builder_version"] == ds.builder_version
    path = write_entry(entry, tmp_path / "subs", "mine")
    assert read_entry(path).folds["eth"]["min_ade"] == entry["folds"]["eth"]["min_ade"]
    with pytest.raises(OutputError, match="already exists"):
        write_entry(entry, tmp_path / "subs", "mine")
    assert not list((tmp_path / "subs").glob(".*"))  # no temporary left behind


def test_verify_rescores_and_catches_changes(tiny_report_ds, tmp_path) -> None:
    ds = Dataset.open(tiny_report_ds)
    pred = _external(ds, tmp_path)
    path = write_entry(score_submission(pred, ds, "mine"), tmp_path, "mine")
    ok = verify_entry(path, pred, ds)
    assert set(ok["folds"]) == {"eth", "hotel"}
    obj = json.loads(path.read_text())
    obj["folds"]["eth"]["min_ade"] *= 0.9  # a flattering edit
    path.write_text(json.dumps(obj))
    with pytest.raises(EntryError, match="eth min_ade is .* in the entry but .* re-scored"):
        verify_entry(path, pred, ds)
    (tmp_path / "o").mkdir()
    other = _external(ds, tmp_path / "o", err=0.7)
    with pytest.raises(EntryError, match="is not the file"):
        verify_entry(path, other, ds)


def test_run_records_are_entries_and_verify_per_fold(grid, tiny_report_ds, tmp_path) -> None:
    run_dir = next(p for p in sorted(grid.iterdir()) if "cofe" in p.name)
    rec, name = record_entry(run_dir)
    path = write_entry(rec, tmp_path, name)
    e = read_entry(path)
    assert e.kind == "run" and e.seed == rec["seed"] and e.fold_set == ("eth", "hotel")
    assert e.name == "linear + cofe + vrnn"
    res = verify_entry(path, run_dir / "predictions" / "hotel.npz", Dataset.open(tiny_report_ds))
    assert list(res["folds"]) == ["hotel"]


def test_a_bad_entry_is_refused_naming_the_field(grid, tiny_report_ds, tmp_path) -> None:
    ds = Dataset.open(tiny_report_ds)
    entry = score_submission(_external(ds, tmp_path), ds, "mine")
    bad = json.loads(json.dumps(entry))
    bad["folds"]["eth"]["min_ade"] = -1
    (tmp_path / "subs").mkdir()
    (tmp_path / "subs" / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(EntryError, match=r"bad.json: field folds/eth/min_ade: -1 is less than"):
        load_entries(tmp_path / "subs")
    rec, _ = record_entry(next(grid.iterdir()))
    del rec["dataset"]["content_hash"]
    (tmp_path / "subs" / "bad.json").write_text(json.dumps(rec))
    with pytest.raises(EntryError, match="field dataset: 'content_hash' is a required"):
        load_entries(tmp_path / "subs")
    bad = json.loads(json.dumps(entry))
    bad["extra"] = 1
    (tmp_path / "subs" / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(EntryError, match="Additional properties"):
        load_entries(tmp_path / "subs")


def test_predictions_are_never_unpickled(tiny_report_ds, tmp_path) -> None:
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (Path.write_text, (marker, "x"))

    ds = Dataset.open(tiny_report_ds)
    sd = ds.split("eth", "test")
    arrays = {k: np.asarray(v) for k, v in sd.agent_keys().items()}
    arrays["pred"] = np.array([Evil()] * sd.num_agents, dtype=object)
    np.savez(tmp_path / "evil.npz", **arrays)
    with pytest.raises(SubmissionError):
        score_submission(tmp_path / "evil.npz", ds, "evil")
    (tmp_path / "raw.npz").write_bytes(pickle.dumps(Evil()))
    with pytest.raises(SubmissionError, match="not an .npz"):
        score_submission(tmp_path / "raw.npz", ds, "evil")
    assert not marker.exists()


def test_names_become_safe_file_names_and_meta_is_checked() -> None:
    assert slug("<script>alert(1)</script>") == "script-alert-1-script"
    assert slug("../../etc/passwd") == "etc-passwd" and slug("...") == "entry"
    assert parse_meta(["paper=arXiv 1", "code=x=y"]) == {"paper": "arXiv 1", "code": "x=y"}
    with pytest.raises(EntryError, match="given twice"):
        parse_meta(["a=1", "a=2"])
    with pytest.raises(EntryError, match="expected KEY=VALUE"):
        parse_meta(["novalue"])
