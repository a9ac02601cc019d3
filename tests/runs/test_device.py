"""`run --device`: a CUDA device torch cannot see is refused in one line before any file is
written, and a run whose plugins are not torch modules records the CPU it ran on."""

from __future__ import annotations

import json

import pytest
import torch

from t2fpv_bench import cli
from t2fpv_bench.runs import RunConfig, RunError
from t2fpv_bench.runs.execute import run_device
from t2fpv_bench.runs.plugins import PluginSet

SUP = "tests.support"


def _args(ds, out, predictor, *extra):
    return ["run", "--imputer", "linear", "--predictor", predictor, "--profile", "smoke",
            "--folds", "eth", "--dataset", str(ds), "--out", str(out), "--no-progress", *extra]


def test_cuda_without_cuda_is_one_line_and_writes_nothing(tiny_ds, tmp_path, capsys,
                                                          monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    out = tmp_path / "r"
    rc = cli.main(_args(tiny_ds, out, f"{SUP}:TinyPredictor", "--device", "cuda"))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "--device cuda: CUDA is not available here" in err[0] and "--device cpu" in err[0]
    assert not out.exists()  # so nothing blocks the CPU run into the same directory


def test_a_run_without_torch_plugins_records_cpu(tiny_ds, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    out = tmp_path / "r"
    assert cli.main(_args(tiny_ds, out, f"{SUP}:ConstantVelocity", "--device", "cuda",
                          "--json")) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["device"] == "cpu" and record["environment"]["device"] == "cpu"
    assert json.loads((out / "run.json").read_text())["device"] == "cpu"
    # the same run asked for on the CPU is the same run (the fingerprint matches)
    assert cli.main(_args(tiny_ds, out, f"{SUP}:ConstantVelocity", "--json")) == 0
    assert json.loads(capsys.readouterr().out)["folds"]["eth"] == record["folds"]["eth"]


def test_run_device_keeps_a_visible_cuda_device(monkeypatch):
    config = RunConfig(imputer="linear", predictor=f"{SUP}:TinyPredictor", device="cuda")
    plugins = PluginSet.load(config)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert run_device("cuda", plugins) == "cuda"
    assert run_device("cpu", plugins) == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(RunError, match="^--device cuda: CUDA is not available"):
        run_device("cuda", plugins)
