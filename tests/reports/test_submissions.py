"""Submissions: a predictions file scored by the harness (min over K taken here), written with
its sha256, verified against its entry number by number (exactly); run records and harness
baselines as entries; names, profiles, dates and numbers checked (bad entries refused naming
the field, before any scoring where they can be); one file name per entry name and one entry per
predictions file; predictions never unpickled."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench import cli
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.errors import BenchError, OutputError, SubmissionError
from t2fpv_bench.evaluation import evaluate
from t2fpv_bench.predictions import write_predictions
from t2fpv_bench.raw import FOLDS, sha256_file
from t2fpv_bench.reports.baselines import dataset_family
from t2fpv_bench.reports.submissions import (
    EntryError,
    check_name,
    load_entries,
    parse_meta,
    read_entry,
    record_entry,
    score_submission,
    slug,
    validate_submission,
    write_entry,
)
from t2fpv_bench.reports.verify import verify_entry
from t2fpv_bench.runs.record import RecordError, read_record
from t2fpv_bench.training.profiles import PROFILES
from t2fpv_bench.training.provenance import code_version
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
    assert entry["scored_by"] == code_version()  # the harness: version, git commit, dirty flag
    path = write_entry(entry, tmp_path / "subs", "mine")
    assert read_entry(path).folds["eth"]["min_ade"] == entry["folds"]["eth"]["min_ade"]
    with pytest.raises(OutputError, match="already exists"):
        write_entry(entry, tmp_path / "subs", "mine")
    assert not list((tmp_path / "subs").glob(".*"))  # no temporary left behind


def _edit(path: Path, change) -> None:
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(obj))


def test_verify_rescores_and_compares_every_number_exactly(tiny_report_ds, tmp_path) -> None:
    ds = Dataset.open(tiny_report_ds)
    pred = _external(ds, tmp_path)
    path = write_entry(score_submission(pred, ds, "mine"), tmp_path, "mine")
    ok = verify_entry(path, pred, ds)
    assert set(ok["folds"]) == {"eth", "hotel"}
    assert {"folds", "average", "all_folds", "profile_definition"} <= set(ok["checked"])
    pristine = path.read_text()
    edits = {  # each stored number, changed: every one is caught, naming the field
        "folds/eth/min_ade": lambda o: o["folds"]["eth"].update(
            min_ade=o["folds"]["eth"]["min_ade"] * 0.9),  # a flattering edit
        # one unit in the last place: a loose tolerance (rel 1e-9) would let it through
        "folds/hotel/det_min_fde": lambda o: o["folds"]["hotel"].update(
            det_min_fde=float(np.nextafter(o["folds"]["hotel"]["det_min_fde"], 0))),
        "folds/eth/ego_min_ade": lambda o: o["folds"]["eth"].update(ego_min_ade=0.1),
        "folds/eth/slices/0/min_ade": lambda o: o["folds"]["eth"]["slices"]["0"].update(
            min_ade=o["folds"]["eth"]["slices"]["0"]["min_ade"] + 1e-12),
        "average/min_fde": lambda o: o["average"].update(min_fde=0.01),
        "all_folds": lambda o: o.update(all_folds=True),  # a two-fold entry claiming five
        "profile_definition/epochs": lambda o: o["profile_definition"].update(epochs=1000),
    }
    for field_path, change in edits.items():
        path.write_text(pristine)
        _edit(path, change)
        with pytest.raises(EntryError, match=f"mine.json: {field_path}: .* stored, .* computed"):
            verify_entry(path, pred, ds)
    path.write_text(pristine)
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
    ds = Dataset.open(tiny_report_ds)
    hotel = run_dir / "predictions" / "hotel.npz"
    res = verify_entry(path, hotel, ds)
    assert list(res["folds"]) == ["hotel"]
    assert res["checked"] == ["folds/hotel/test", "average (with all_folds)", "profile"]
    pristine = path.read_text()
    edits = {
        "folds/hotel/test/slices/0/min_fde": lambda o: o["folds"]["hotel"]["test"]["slices"][
            "0"].update(min_fde=o["folds"]["hotel"]["test"]["slices"]["0"]["min_fde"] * 0.5),
        "average/all_folds": lambda o: o["average"].update(all_folds=True),
        # another fold's number: not re-scored from this file, but the average no longer
        # follows from the folds
        "average/min_ade": lambda o: o["folds"]["eth"]["test"].update(min_ade=0.01),
        "profile/max_val_scenes": lambda o: o["profile"].update(max_val_scenes=1),
    }
    for field_path, change in edits.items():
        path.write_text(pristine)
        _edit(path, change)
        with pytest.raises(EntryError, match=f"{field_path}: .* stored, .* computed"):
            verify_entry(path, hotel, ds)
    # the settings of a model the run did not use do not bear on it: a profile whose SGNet
    # budget changed leaves a VRNN record valid (catches: the whole profile compared, so one
    # model's new budget would invalidate every record), its own model's settings do
    path.write_text(pristine)
    _edit(path, lambda o: o["profile"]["models"].update(sgnet={"epochs": 3}))
    assert verify_entry(path, hotel, ds)["checked"][-1] == "profile"
    _edit(path, lambda o: o["profile"]["models"].update(vrnn={"epochs": 3}))
    with pytest.raises(EntryError, match="profile/models/vrnn: not recomputed"):
        verify_entry(path, hotel, ds)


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


@pytest.mark.parametrize("name, what", [
    ("   ", "is blank"), ("", "is blank"),
    ("evil\u202egnp.exe", "U\\+202E \\(RIGHT-TO-LEFT OVERRIDE\\)"),
    ("zero\u200bwidth", "U\\+200B"), ("bell\x07", "U\\+0007"), ("two\nlines", "U\\+000A"),
    ("x" * 201, "201 characters, more than the 200"),
])
def test_bad_names_are_refused_before_any_scoring(tiny_report_ds, tmp_path, capsys, name,
                                                   what) -> None:
    missing = tmp_path / "never-read.npz"  # scoring would fail on this first
    with pytest.raises(EntryError, match=what):
        score_submission(missing, Dataset.open(tiny_report_ds), name)
    subs = tmp_path / "subs"
    assert cli.main(["submit", str(missing), "--dataset", str(tiny_report_ds), "--name", name,
                     "--out", str(subs)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--name" in err and "never-read" not in err
    assert not subs.exists()
    assert check_name("x" * 200) == "x" * 200 and check_name("Ünïcode ✓ name") is not None


def test_one_file_name_one_entry_name_and_one_predictions_file(tiny_report_ds, tmp_path
                                                               ) -> None:
    ds = Dataset.open(tiny_report_ds)
    pred = _external(ds, tmp_path)
    subs = tmp_path / "subs"
    first = write_entry(score_submission(pred, ds, "My method"), subs, "My method")
    (tmp_path / "o").mkdir()
    other = _external(ds, tmp_path / "o", err=0.7)
    entry = score_submission(other, ds, "My/method")
    for force in (False, True):  # --force never replaces an entry of another name
        with pytest.raises(EntryError, match="'My/method' and 'My method' both map to the file"):
            write_entry(entry, subs, "My/method", force=force)
    assert json.loads(first.read_text())["name"] == "My method"
    again = score_submission(other, ds, "My method")
    assert write_entry(again, subs, "My method", force=True) == first  # same name: replaced
    assert json.loads(first.read_text())["predictions"]["sha256"] == sha256_file(other)
    with pytest.raises(EntryError, match="'My method' was scored on the same predictions file"):
        write_entry(score_submission(other, ds, "Renamed"), subs, "Renamed")
    assert sorted(p.name for p in subs.iterdir()) == ["My-method.json"]


def test_profiles_are_the_runners_or_a_declared_custom_budget(tiny_report_ds, tmp_path,
                                                              capsys) -> None:
    ds = Dataset.open(tiny_report_ds)
    pred = _external(ds, tmp_path)
    for bad, what in ((("full", None), "unknown profile 'full': expected one of paper, "),
                      (("custom", None), "--profile custom needs --budget"),
                      (("quick", "10 epochs"), "--budget describes a custom profile")):
        with pytest.raises(BenchError, match=what):
            score_submission(pred, ds, "mine", profile=bad[0], budget=bad[1])
        assert not (tmp_path / "subs").exists()
    custom = score_submission(pred, ds, "mine", profile="custom", budget="300 epochs, SGD")
    assert custom["profile_definition"] == {"name": "custom", "description": "300 epochs, SGD"}
    assert score_submission(pred, ds, "q", profile="quick")["profile_definition"] == PROFILES[
        "quick"].to_dict()
    assert cli.main(["submit", str(pred), "--dataset", str(tiny_report_ds), "--name", "m",
                     "--profile", "full", "--out", str(tmp_path / "subs")]) == 2
    assert "unknown profile 'full'" in capsys.readouterr().err
    assert not (tmp_path / "subs").exists()


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_are_refused_in_entries_and_records(grid, tiny_report_ds, tmp_path,
                                                               token) -> None:
    ds = Dataset.open(tiny_report_ds)
    text = json.dumps(score_submission(_external(ds, tmp_path), ds, "mine"))
    subs = tmp_path / "subs"
    subs.mkdir()
    target = '"min_ade": ' + repr(json.loads(text)["folds"]["eth"]["min_ade"])
    assert target in text
    (subs / "bad.json").write_text(text.replace(target, f'"min_ade": {token}', 1))
    with pytest.raises(EntryError, match=f"bad.json: cannot read an entry: {token} is not a "
                                         "finite number"):
        load_entries(subs)
    rec, _ = record_entry(next(grid.iterdir()))
    rec["folds"]["eth"]["test"]["min_ade"] = "@"
    (subs / "bad.json").write_text(json.dumps(rec).replace('"@"', token))
    with pytest.raises(EntryError, match=f"bad.json: cannot read an entry: {token} is not"):
        load_entries(subs)
    with pytest.raises(RecordError, match=f"bad.json: cannot read a run record: {token} is not"):
        read_record(subs / "bad.json")
    bad = json.loads(text)
    bad["average"]["min_fde"] = float(token)  # made in memory: the schema check refuses it
    with pytest.raises(EntryError, match="field average/min_fde: not a finite number"):
        validate_submission(bad, "entry")


@pytest.mark.parametrize("date", ["yesterday", "2026-13-45T00:00:00+00:00",
                                  "2026-01-31 12:00:00", "2026-01-31T12:00:00"])
def test_the_submission_date_is_a_date_time(tiny_report_ds, tmp_path, date) -> None:
    ds = Dataset.open(tiny_report_ds)
    entry = json.loads(json.dumps(score_submission(_external(ds, tmp_path), ds, "mine")))
    validate_submission(entry, "entry")
    entry["submitted"] = date
    with pytest.raises(EntryError, match="field submitted: "):
        validate_submission(entry, "entry")


def test_harness_baselines_are_entries_that_verify(tiny_report_ds, tmp_path, capsys) -> None:
    subs = tmp_path / "subs"
    assert cli.main(["submit", "--baseline", "--dataset", str(tiny_report_ds), "--out",
                     str(subs), "--json"]) == 0
    (written,) = json.loads(capsys.readouterr().out)["entries"]
    path = Path(written["entry"])
    e = read_entry(path)
    name = f"linear + cv (harness baseline, {Dataset.open(tiny_report_ds).content_hash[:12]})"
    assert (e.kind, e.name, e.profile) == ("baseline", name, "untrained")
    assert e.fold_set == FOLDS and written["record"]["baseline"] == {
        "imputer": "linear", "predictor": "cv", "seed": 0,
        "family": dataset_family(Dataset.open(tiny_report_ds))}
    # the predictions are made again, byte for byte, and every number compared
    assert cli.main(["submit", "--verify", str(path), "--dataset", str(tiny_report_ds)]) == 0
    assert "every stored number equal" in capsys.readouterr().out
    _edit(path, lambda o: o["folds"]["zara2"].update(num_agents=o["folds"]["zara2"][
        "num_agents"] + 1))
    assert cli.main(["submit", "--verify", str(path), "--dataset", str(tiny_report_ds)]) == 2
    assert "folds/zara2/num_agents: " in capsys.readouterr().err
