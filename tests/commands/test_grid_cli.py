"""`t2fpv-bench grid` end to end on the tiny dataset: the smoke grid (2 imputers x 1 predictor x
both CoFE settings) with the local pool and with a local Ray instance gives the same numbers as
each other and as `run`; NAOMI is trained once per fold; a second call skips everything; a
failing cell is reported and the others finish; bad names fail first; Ctrl-C stops promptly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.runs import RunConfig, default_run_dir, run
from tests import support

REPO = Path(__file__).resolve().parents[2]
TINY = "tests.support:TinyPredictor"
CELLS = ["linear-none-tiny-smoke-seed1", "linear-cofe-tiny-smoke-seed1",
         "naomi-none-tiny-smoke-seed1", "naomi-cofe-tiny-smoke-seed1"]


def _grid(ds: Path, out: Path, *extra: str) -> list[str]:
    return ["grid", "--imputers", "linear,naomi", "--predictors", TINY, "--cofe", "both",
            "--profile", "smoke", "--folds", "eth", "--dataset", str(ds), "--out", str(out),
            "--workers", "2", "--no-progress", *extra]


def _fold_tests(out: Path) -> dict[str, dict]:
    return {c: json.loads((out / c / "folds" / "eth.json").read_text())["test"] for c in CELLS}


@pytest.fixture(scope="module")
def local_grid(tiny_ds, tmp_path_factory):
    """The smoke grid on the local pool: (output dir, cache dir, summary, exit code)."""
    root = tmp_path_factory.mktemp("local")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("T2FPV_BENCH_CACHE", str(root / "cache"))
        mp.setenv("PYTHONPATH", str(REPO))
        argv = _grid(tiny_ds, root / "g", "--json")
        rc = cli.main(argv)
    return root / "g", root / "cache", rc


def test_local_grid_records_every_cell_and_trains_naomi_once(local_grid, capsys):
    out, cache, rc = local_grid
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(CELLS)
    for cell in CELLS:
        rec = json.loads((out / cell / "result.json").read_text())
        assert rec["status"] == "complete" and list(rec["folds"]) == ["eth"]
        assert rec["folds_requested"] == ["eth"]
        stage = rec["folds"]["eth"]["imputer_stage"]
        if cell.startswith("naomi"):  # trained by the grid's imputer task, found by the runs
            assert stage["cached"] is True
        else:
            assert stage is None
    assert len(list((cache / "imputers").glob("*/model.pt"))) == 1


def test_local_grid_numbers_are_those_of_run(local_grid, tiny_ds, tmp_path):
    out, _, _ = local_grid
    rec = run(RunConfig(imputer="linear", predictor=TINY, corrector="cofe", profile="smoke",
                        folds=("eth",), dataset=tiny_ds, out=tmp_path / "alone",
                        progress=False))
    assert rec["folds"]["eth"]["test"] == _fold_tests(out)["linear-cofe-tiny-smoke-seed1"]


def test_second_call_skips_every_finished_fold(local_grid, tiny_ds, capsys, monkeypatch):
    out, cache, _ = local_grid
    monkeypatch.setenv("T2FPV_BENCH_CACHE", str(cache))
    before = {c: (out / c / "folds" / "eth.json").stat().st_mtime_ns for c in CELLS}
    rc = cli.main(_grid(tiny_ds, out, "--json"))
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert summary["tasks"] == {"run": 4, "skipped": 4, "failed": 0}  # only the 4 records
    assert before == {c: (out / c / "folds" / "eth.json").stat().st_mtime_ns for c in CELLS}
    assert {c["run"]: c["average"]["min_ade"] for c in summary["cells"]} == {
        c: t["min_ade"] for c, t in _fold_tests(out).items()}


def test_ray_gives_the_numbers_of_the_local_pool(local_grid, tiny_ds, tmp_path, monkeypatch,
                                                 capsys):
    pytest.importorskip("ray")
    out, _, _ = local_grid
    monkeypatch.setenv("T2FPV_BENCH_CACHE", str(tmp_path / "cache"))  # NAOMI trained anew
    monkeypatch.setenv("PYTHONPATH", str(REPO))  # Ray's workers import tests.support
    rc = cli.main(_grid(tiny_ds, tmp_path / "g", "--executor", "ray", "--format", "csv"))
    table = capsys.readouterr().out
    assert rc == 0
    assert _fold_tests(tmp_path / "g") == _fold_tests(out)
    assert len(list((tmp_path / "cache" / "imputers").glob("*/model.pt"))) == 1
    header, *rows = table.splitlines()
    assert header == "imputer,corrector,predictor,seed,folds,minADE,minFDE,status"
    assert len(rows) == 4


def test_failing_cell_is_reported_and_the_others_finish(tiny_ds, tmp_path, capsys,
                                                        monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    rc = cli.main(["grid", "--imputers", "linear", "--predictors",
                   f"{TINY},tests.support:RaisingPredictor", "--cofe", "off", "--profile",
                   "smoke", "--folds", "eth", "--dataset", str(tiny_ds), "--out",
                   str(tmp_path / "g"), "--workers", "2", "--no-progress", "--format", "md"])
    cap = capsys.readouterr()
    assert rc == 1
    failed = [ln for ln in cap.err.splitlines() if ln.startswith("t2fpv-bench: failed:")]
    assert [ln.split(": ")[2] for ln in failed] == ["linear-none-raiser-smoke-seed1 fold eth"]
    row = next(ln for ln in cap.out.splitlines() if "| linear-none" in ln or "TinyPredictor" in ln)
    assert "complete" in row and "1/1" in row
    rec = json.loads((tmp_path / "g" / "linear-none-tiny-smoke-seed1" / "result.json").read_text())
    assert rec["status"] == "complete" and list(rec["folds"]) == ["eth"]
    assert "| failed |" in cap.out


def test_bad_name_fails_before_any_work(tiny_ds, tmp_path, capsys):
    rc = cli.main(["grid", "--imputers", "linear,naomii", "--predictors", "vrnn",
                   "--dataset", str(tiny_ds), "--out", str(tmp_path / "g")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "did you mean 'naomi'" in err[0]
    assert not (tmp_path / "g").exists()


def test_ctrl_c_stops_the_pool_promptly(tiny_ds, tmp_path):
    calls = tmp_path / "calls"
    env = {**os.environ, "PYTHONPATH": str(REPO), "T2FPV_TEST_SLEEP": "0.5",
           "T2FPV_TEST_CALLS": str(calls), "T2FPV_BENCH_CACHE": str(tmp_path / "cache"),
           "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "t2fpv_bench", "grid", "--imputers", "linear", "--predictors",
         "tests.support:SlowPredictor", "--cofe", "off", "--seeds", "1,2", "--profile",
         "smoke", "--folds", "eth", "--dataset", str(tiny_ds), "--out", str(tmp_path / "g"),
         "--workers", "2", "--no-progress"], env=env, stderr=subprocess.PIPE, text=True,
        preexec_fn=support.default_sigint)
    deadline = time.monotonic() + 600  # a guard against a hang, not a time limit
    while not (calls.exists() and calls.read_text()) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(timeout=300)  # a guard against a hang only: the checks below are the test
    assert rc == 130
    assert "interrupted" in proc.stderr.read()
    n = len(calls.read_text().splitlines())
    time.sleep(2)  # the workers are gone: no more training steps
    assert len(calls.read_text().splitlines()) == n
    assert not list((tmp_path / "g").glob("*/folds/eth.json"))


def test_cofe_mode_options_and_workers_reach_the_grid(tmp_path, monkeypatch, capsys):
    import t2fpv_bench.grid as grid

    seen = {}

    def fake(spec, **kw):
        seen["spec"], seen["kw"] = spec, kw
        return {"failures": [], "cells": []}

    monkeypatch.setattr(grid, "run_grid_spec", fake)
    rc = cli.main(["grid", "--imputers", "linear", "--predictors", "sgnet", "--cofe", "on",
                   "--cofe-mode", "e2e", "--corrector-opt", "replace=all", "--workers", "2",
                   "--out", str(tmp_path / "g"), "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out) == {"failures": [], "cells": []}
    spec = seen["spec"]
    assert spec.cofe_mode == "e2e" and spec.cofe_options == {"replace": "all"}
    assert seen["kw"]["jobs"] == 2 and seen["kw"]["executor"] == "local"


def test_correctors_and_their_options_reach_the_grid(tmp_path, monkeypatch, capsys):
    import t2fpv_bench.grid as grid

    seen = {}

    def fake(spec, **kw):
        seen["spec"] = spec
        return {"failures": [], "cells": []}

    monkeypatch.setattr(grid, "run_grid_spec", fake)
    base = ["grid", "--imputers", "linear", "--predictors", "vrnn", "--out", str(tmp_path),
            "--json"]
    assert cli.main([*base, "--correctors", "none,egofix", "--corrector-opt",
                     "hidden_size=16"]) == 0
    spec = seen["spec"]
    # Catches: the options given to CoFE (as under --cofe) instead of the one corrector named.
    assert spec.correctors == ("none", "egofix") and spec.cofe_options == {}
    assert spec.corrector_options == {"egofix": {"hidden_size": 16}}
    assert cli.main([*base, "--correctors", "none,cofe", "--corrector-opt",
                     "replace=all"]) == 0
    assert seen["spec"].cofe_options == {"replace": "all"}
    assert seen["spec"].corrector_options == {}
    capsys.readouterr()
    # several correctors: whose options they are is ambiguous, so they are refused
    assert cli.main([*base, "--correctors", "cofe,egofix", "--corrector-opt", "e2e=true"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--corrector-opt with 2 correctors" in err[0]
    with pytest.raises(SystemExit):  # argparse: --cofe and --correctors exclude each other
        cli.main([*base, "--cofe", "on", "--correctors", "cofe"])


def test_a_grid_over_correctors_runs_egofix_cells_as_run_would(tiny_ds, tmp_path, monkeypatch,
                                                                capsys):
    monkeypatch.setenv("T2FPV_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    rc = cli.main(["grid", "--imputers", "linear", "--predictors", TINY, "--correctors",
                   "none,egofix", "--corrector-opt", "hidden_size=8", "--profile", "smoke",
                   "--folds", "eth", "--dataset", str(tiny_ds), "--out", str(tmp_path / "g"),
                   "--workers", "1", "--no-progress", "--json"])
    assert rc == 0
    cells = {c["run"]: c for c in json.loads(capsys.readouterr().out)["cells"]}
    config = RunConfig(imputer="linear", predictor=TINY, corrector="egofix",
                       corrector_options={"hidden_size": 8}, profile="smoke", folds=("eth",),
                       dataset=tiny_ds, progress=False)
    name = default_run_dir(config).name  # options make part of the name, as for `run`
    # Catches: the egofix cell run without its corrector or its option, the summary's
    # corrector column wrong, the grid's numbers differing from `run`'s for the same cell.
    assert {n: (c["corrector"], c["cofe"]) for n, c in cells.items()} == {
        "linear-none-tiny-smoke-seed1": (None, False),
        name: ("egofix", False)}
    assert name.startswith("linear-egofix")
    rec = json.loads((tmp_path / "g" / name / "result.json").read_text())
    assert rec["plugins"]["corrector"]["name"] == "egofix"
    assert rec["plugin_options"]["corrector"] == {"hidden_size": 8}
    alone = tmp_path / "alone"
    run(replace(config, out=alone))
    ours = json.loads((alone / "folds" / "eth.json").read_text())["test"]
    grid_fold = tmp_path / "g" / name / "folds" / "eth.json"
    assert json.loads(grid_fold.read_text())["test"] == ours


def test_dry_run_lists_finished_and_remaining_folds_and_runs_nothing(tiny_ds, tmp_path,
                                                                    monkeypatch, capsys):
    monkeypatch.setenv("T2FPV_BENCH_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "g"
    done = RunConfig(imputer="linear", predictor=TINY, profile="smoke", folds=("eth",),
                     dataset=tiny_ds, out=out / "linear-none-tiny-smoke-seed1", progress=False)
    run(done)  # one fold of one cell finished by `run`
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    argv = ["grid", "--imputers", "linear", "--predictors", TINY, "--cofe", "both",
            "--profile", "smoke", "--folds", "eth", "hotel", "--dataset", str(tiny_ds),
            "--out", str(out), "--dry-run", "--no-progress"]
    assert cli.main([*argv, "--json"]) == 0
    preview = json.loads(capsys.readouterr().out)
    cells = {c["run"]: c for c in preview["cells"]}
    # Catches: a finished fold listed as to run (or the reverse), a dry run that trains or
    # creates run directories, finished work given estimated time.
    assert {n: (c["finished"], c["to_run"]) for n, c in cells.items()} == {
        "linear-none-tiny-smoke-seed1": (["eth"], ["hotel"]),
        "linear-cofe-tiny-smoke-seed1": ([], ["eth", "hotel"])}
    assert preview["tasks"] == {"imputer": 0, "fold": 3, "records": 2, "folds_finished": 1}
    assert all(c["estimated_s"] > 0 for c in cells.values())
    assert preview["estimated_s"] == pytest.approx(sum(c["estimated_s"] for c in cells.values()))
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before
    assert cli.main([*argv, "--no-estimate"]) == 0
    text = capsys.readouterr().out
    assert "eth hotel" in text and "not estimated (--no-estimate)" in text
    assert cli.main([*argv[:-2], "--no-estimate"]) == 2  # only with --dry-run
    assert "--no-estimate goes with --dry-run" in capsys.readouterr().err
