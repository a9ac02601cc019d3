"""A run killed with SIGKILL mid-training resumes where it stopped and ends with the numbers of
an uninterrupted run (subprocess test, ~10 s: it has to start, kill and restart a process)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.runs import RunConfig, run
from t2fpv_bench.training.checkpoint import load_checkpoint
from tests import support as S

TESTS = Path(__file__).resolve().parents[2]  # the repository root: `tests.support` imports
SUP = "tests.support"


def _cmd(ds: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "t2fpv_bench", "run", "--imputer", "linear",
            "--predictor", f"{SUP}:SlowPredictor", "--corrector", f"{SUP}:TinyCorrector",
            "--profile", "smoke", "--folds", "eth", "hotel", "--dataset", str(ds),
            "--out", str(out), "--no-progress", "--json"]


def _env(tmp: Path, sleep: float, calls: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    env.update(T2FPV_BENCH_CACHE=str(tmp / "cache"), T2FPV_TEST_SLEEP=str(sleep),
               T2FPV_TEST_CALLS=str(calls), OMP_NUM_THREADS="1")
    return env


def test_sigkill_then_rerun_equals_uninterrupted(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    ds = S.build_tiny_dataset(tmp_path / "tiny")
    out = tmp_path / "killed"
    calls = tmp_path / "calls.txt"
    proc = subprocess.Popen(_cmd(ds, out), env=_env(tmp_path, 0.6, calls),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    target = out / "checkpoints" / "hotel.pt"  # eth finished, hotel's epoch 1 checkpointed
    deadline = time.monotonic() + 600  # a guard against a hang, not a time limit
    while not target.exists():
        if proc.poll() is not None:
            pytest.fail(f"run ended before it could be killed: {proc.stderr.read().decode()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("no checkpoint appeared within 600 s")
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    stopped_at = load_checkpoint(target)["epoch"]
    assert stopped_at == 1  # killed mid-training of fold hotel (smoke has 2 epochs)
    partial = json.loads((out / "result.json").read_text())
    assert partial["status"] == "running" and list(partial["folds"]) == ["eth"]
    eth_stamp = (out / "folds" / "eth.json").stat().st_mtime_ns
    assert not (out / "folds" / "hotel.json").exists()

    calls.write_text("")
    done = subprocess.run(_cmd(ds, out), env=_env(tmp_path, 0.0, calls), capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    resumed = json.loads(done.stdout)
    # only hotel's remaining epoch was trained (1 batch per epoch on the tiny dataset)
    assert calls.read_text().count("loss") == 2 - stopped_at
    assert (out / "folds" / "eth.json").stat().st_mtime_ns == eth_stamp

    monkeypatch.setenv("T2FPV_BENCH_CACHE", str(tmp_path / "cache2"))
    monkeypatch.delenv("T2FPV_TEST_CALLS", raising=False)
    monkeypatch.delenv("T2FPV_TEST_SLEEP", raising=False)
    straight = run(RunConfig(imputer="linear", predictor=f"{SUP}:SlowPredictor",
                             corrector=f"{SUP}:TinyCorrector", profile="smoke",
                             folds=["eth", "hotel"], dataset=ds, out=tmp_path / "straight",
                             progress=False))
    assert resumed["status"] == straight["status"] == "complete"
    for fold in ("eth", "hotel"):
        a, b = resumed["folds"][fold], straight["folds"][fold]
        assert a["test"] == b["test"]
        assert a["history_error"] == b["history_error"]
        assert a["best_epoch"] == b["best_epoch"]
        strip = [{k: e[k] for k in ("epoch", "train_loss", "train_losses", "val_score")}
                 for e in a["training"]["epochs"]]
        assert strip == [{k: e[k] for k in ("epoch", "train_loss", "train_losses", "val_score")}
                         for e in b["training"]["epochs"]]
        with np.load(out / a["predictions"]) as pa, \
                np.load(tmp_path / "straight" / b["predictions"]) as pb:
            assert np.array_equal(pa["pred"], pb["pred"])
    assert resumed["average"] == straight["average"]
