"""`t2fpv-bench run` on the command line: --json, the table, argument errors, the default
dataset (built once from raw data into the cache, then reused and verified)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.dataset.cache import open_dataset
from t2fpv_bench.errors import DatasetError
from tests import support as S

SUP = "tests.support"


def _args(ds: Path, out: Path, *extra: str) -> list[str]:
    return ["run", "--imputer", "linear", "--predictor", f"{SUP}:TinyPredictor",
            "--profile", "smoke", "--dataset", str(ds), "--out", str(out), "--no-progress",
            *extra]


def test_json_prints_exactly_the_record(tiny_ds, tmp_path, capsys):
    rc = cli.main(_args(tiny_ds, tmp_path / "r", "--folds", "eth", "--json"))
    assert rc == 0
    out = capsys.readouterr().out
    record = json.loads(out)  # one JSON object and nothing else
    assert record == json.loads((tmp_path / "r" / "result.json").read_text())
    assert list(record["folds"]) == ["eth"] and record["profile"]["name"] == "smoke"


def test_table_lists_folds_and_average(tiny_ds, tmp_path, capsys):
    rc = cli.main(_args(tiny_ds, tmp_path / "r", "--folds", "hotel", "zara2"))
    assert rc == 0
    out = capsys.readouterr().out
    record = json.loads((tmp_path / "r" / "result.json").read_text())
    lines = out.splitlines()
    for fold in ("hotel", "zara2"):
        row = next(ln for ln in lines if ln.startswith(fold))
        assert f"{record['folds'][fold]['test']['min_ade']:.4f}" in row
        assert f"{record['folds'][fold]['test']['min_fde']:.4f}" in row
    avg = next(ln for ln in lines if ln.startswith("avg*"))
    assert f"{record['average']['min_ade']:.4f}" in avg
    assert "not all 5 folds" in out


def test_cofe_corrector_option_and_name(tiny_ds, tmp_path, capsys):
    rc = cli.main(_args(tiny_ds, tmp_path / "r", "--folds", "eth", "--corrector",
                        f"{SUP}:TinyCorrector", "--json"))
    assert rc == 0
    record = json.loads(capsys.readouterr().out)
    assert record["run"] == "linear-tinycorr-tiny-smoke-seed1"
    assert record["plugins"]["corrector"]["origin"] == f"{SUP}:TinyCorrector"


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--cofe-mode", "e2e"], "--cofe-mode needs --cofe"),
        (["--cofe", "--corrector", "other"], "contradict"),
        (["--threads", "0"], "at least 1"),
        # a seed torch cannot take (traceback), a negative one, and learning rates the record
        # schema refuses only after a whole fold has trained: all refused before any work
        (["--seed", "99999999999999999999"], "--seed 99999999999999999999: expected an integer"),
        (["--seed", "-5"], "--seed -5: expected an integer from 0"),
        (["--lr", "-1"], "--lr -1.0: expected a finite number above 0"),
        (["--lr", "nan"], "--lr nan: expected a finite number above 0"),
        (["--lr", "0"], "--lr 0.0: expected a finite number above 0"),
    ],
)
def test_argument_errors_are_one_line(tiny_ds, tmp_path, capsys, extra, needle):
    rc = cli.main(_args(tiny_ds, tmp_path / "r", *extra))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("seed", ["-1", str(2**63)])
def test_predict_impute_and_run_agree_on_seeds(tiny_ds, tmp_path, capsys, seed):
    """One rule for every --seed: what ``run`` refuses, ``predict`` and ``impute`` refuse too
    (``predict`` used to take -1), with the same line, before writing anything."""
    lines = []
    for argv in (_args(tiny_ds, tmp_path / "r", "--seed", seed),
                 ["predict", "--imputer", "linear", "--predictor", "cv", "--dataset",
                  str(tiny_ds), "--folds", "eth", "--out", str(tmp_path / "p.npz"),
                  "--seed", seed],
                 ["impute", "--imputer", "linear", "--dataset", str(tiny_ds), "--folds", "eth",
                  "--profile", "smoke", "--no-progress", "--seed", seed]):
        rc = cli.main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1, (argv[0], err)
        lines.append(err[0])
    assert len(set(lines)) == 1 and f"--seed {seed}: expected an integer from 0" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_unknown_plugin_is_one_line(tiny_ds, tmp_path, capsys):
    rc = cli.main(["run", "--imputer", "linear", "--predictor", "no_such_predictor_xyz",
                   "--dataset", str(tiny_ds), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no_such_predictor_xyz" in err[0]


def test_default_dataset_is_built_once_cached_and_verified(tmp_path, monkeypatch):
    import t2fpv_bench.dataset.build as build

    raw = S.write_tiny_raw(tmp_path / "raw")
    real = build.build_dataset
    calls = []

    def fake_build(raw_dir, out_dir, source="sim", seed=0, workers=1, progress=True):
        calls.append((Path(raw_dir), source, seed))
        # bev stands in for sim here: the cache logic is what is under test
        return real(raw_dir, out_dir, source="bev", seed=seed, workers=workers,
                    progress=False)

    monkeypatch.setattr(build, "build_dataset", fake_build)
    first = open_dataset(None, raw)
    assert calls == [(raw, "sim", 0)]
    assert first.root.parent == tmp_path / "cache" / "datasets"
    second = open_dataset(None, raw)
    assert len(calls) == 1 and second.content_hash == first.content_hash
    # same raw data via $T2FPV_BENCH_RAW: the same cache entry
    monkeypatch.setenv("T2FPV_BENCH_RAW", str(raw))
    assert open_dataset(None, None).root == first.root and len(calls) == 1
    # a corrupted cache entry is refused, naming the file
    victim = first.root / "eth" / "test.npz"
    victim.write_bytes(victim.read_bytes()[:-10])
    with pytest.raises(DatasetError, match="eth/test.npz"):
        open_dataset(None, raw)
    # other raw data is another cache entry
    changed = sorted((raw / "eth" / "test").glob("*.txt"))[0]
    changed.write_text(changed.read_text() + "0\t99\t50.0\t50.0\n")
    open_dataset(None, raw)
    assert len(calls) == 2


def test_sgnet_with_cofe_e2e_runs_end_to_end(tmp_path, capsys):
    tiny_ds = S.build_tiny_dataset(tmp_path / "small", peds=4, frames=30)
    rc = cli.main(["run", "--imputer", "linear", "--predictor", "sgnet", "--cofe",
                   "--cofe-mode", "e2e", "--profile", "smoke", "--folds", "zara1",
                   "--dataset", str(tiny_ds), "--out", str(tmp_path / "r"), "--no-progress",
                   "--json"])
    assert rc == 0
    record = json.loads(capsys.readouterr().out)
    assert re.fullmatch(r"linear-cofe_[0-9a-f]{8}-sgnet-smoke-seed1", record["run"])
    assert record["plugin_config"]["corrector"]["mode"] == "e2e"
    assert record["plugins"]["predictor"]["name"] == "sgnet"
    fold = record["folds"]["zara1"]
    assert set(fold["training"]["epochs"][0]["train_losses"]) == {
        "corrector 'cofe'", "predictor 'sgnet'"}
    assert record["training"]["lr"] == 1e-4
    rc = cli.main(["evaluate", str(tmp_path / "r" / fold["predictions"]), "--dataset",
                   str(tiny_ds), "--json"])
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["folds"]["zara1"] == fold["test"]
