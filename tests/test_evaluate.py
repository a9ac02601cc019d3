"""`predict` and `evaluate` on a small hand-made dataset: round trip, tables, one-line errors."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.cli import main
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.dataset.format import MANIFEST, canonical_hash
from t2fpv_bench.dataset.npzio import write_npz
from t2fpv_bench.interp import fill_linear
from t2fpv_bench.metrics import min_ade_fde, missing_fraction, summarize
from t2fpv_bench.predictions import read_predictions, write_predictions
from t2fpv_bench.raw import FOLDS, SPLITS, sha256_file

SCENES = {"eth": 6, "hotel": 4, "univ": 5, "zara1": 3, "zara2": 3}


def _split_arrays(fold: str, split: str, num_scenes: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    files = ([f"{fold}/{split}/a.txt", f"{fold}/{split}/b.txt"] if fold == "univ"
             else [f"{fold}/{split}/a.txt"])
    sizes = rng.integers(2, 5, num_scenes)
    start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n = int(start[-1])
    scene = np.repeat(np.arange(num_scenes), sizes)
    xy = np.cumsum(rng.normal(size=(n, 20, 2)) * 0.3 + 0.4, axis=1).astype(np.float32)
    is_ego = np.zeros(n, bool)
    is_ego[start[:-1]] = True
    valid = rng.random((n, 8)) < 0.6
    valid[:, [0, 3, 7]] = True
    valid[is_ego] = True
    obs = np.where(valid[..., None], xy[:, :8] + rng.normal(size=(n, 8, 2)) * 0.1, np.nan)
    agent_id = np.zeros(n, np.int64)
    ego_id = (scene * 7 % 5).astype(np.int64)  # ego ids repeat across windows
    for s in range(num_scenes):
        agent_id[start[s]:start[s + 1]] = ego_id[start[s]] + np.arange(sizes[s])
    return {
        "scene_start": start,
        "obs": obs.astype(np.float32),
        "valid": valid,
        "heading": np.zeros((n, 8), np.float32),
        "gt_hist": xy[:, :8],
        "gt_fut": xy[:, 8:],
        "is_ego": is_ego,
        "file_index": (scene % len(files)).astype(np.int32),
        "raw_files": np.array(files),
        "window_start": (scene * 10).astype(np.int64),
        "ego_id": ego_id,
        "agent_id": agent_id,
    }


def make_dataset(root: Path) -> Path:
    """Write a tiny dataset in the documented format (docs/dataset-format.md)."""
    files, stats = {}, {}
    for i, fold in enumerate(FOLDS):
        (root / fold).mkdir(parents=True)
        for j, split in enumerate(SPLITS):
            arrays = _split_arrays(fold, split, SCENES[fold], seed=10 * i + j)
            rel = f"{fold}/{split}.npz"
            write_npz(root / rel, arrays)
            files[rel] = sha256_file(root / rel)
            stats.setdefault(fold, {})[split] = {
                "num_ego": int(arrays["is_ego"].sum()), "num_dets": int((~arrays["is_ego"]).sum())
            }
    manifest = {"format_version": 1, "builder_version": "test", "source": "sim", "seed": 0,
                "params": {}, "raw_files": {}, "files": files,
                "content_hash": canonical_hash(files), "stats": stats}
    (root / MANIFEST).write_text(json.dumps(manifest), encoding="utf-8")
    return root


PLUGIN = textwrap.dedent(
    '''
    import numpy as np
    import torch
    from t2fpv_bench.api import Corrector, Predictor

    class NoisyCV(Predictor):
        name = "noisy-cv"
        version = "1"

        def predict(self, batch, history, k=20, seed=0):
            vel = history[:, -1] - history[:, -2]
            fut = history[:, -1][:, None] + vel[:, None] * np.arange(1, 13)[None, :, None]
            rng = np.random.default_rng(seed)
            return fut[:, None] + rng.normal(size=(len(history), k, 12, 2)) * 0.2

    class Shift(Corrector):
        name = "shift"

        def correct(self, batch, history):
            return history + 1.0

    class Learned(torch.nn.Module, Predictor):
        name = "learned"

        def __init__(self):
            super().__init__()
            self.scale = torch.nn.Parameter(torch.ones(()))

        def predict(self, batch, history, k=20, seed=0):
            return history[:, -1][:, None, None].repeat(1, k, 12, 1)
    '''
)


@pytest.fixture()
def dataset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    (tmp_path / "evalplug").mkdir()
    (tmp_path / "evalplug" / "evalplug_mod.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path / "evalplug"))
    return make_dataset(tmp_path / "ds")


def _run(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def _direct(ds: Dataset, fold: str, pred_path: Path) -> dict:
    sd = ds.split(fold, "test")
    preds = read_predictions(pred_path)
    mask = np.char.startswith(preds.keys["raw_file"], f"{fold}/")
    a = sd.arrays
    # the file lists agents in split order, so row i of the fold is agent i
    ade, fde = min_ade_fde(preds.pred[mask], a["gt_fut"])
    return summarize(ade, fde, a["is_ego"], missing_fraction(a["valid"]))


def test_predict_then_evaluate_round_trip(dataset: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "pred.npz"
    rc, stdout, _ = _run(capsys, "predict", "--imputer", "linear", "--predictor",
                         "evalplug_mod:NoisyCV", "--dataset", str(dataset), "--fold", "eth",
                         "--fold", "univ", "--seed", "3", "--out", str(out), "--json")
    assert rc == 0
    summary = json.loads(stdout)
    ds = Dataset.open(dataset)
    n_eth, n_univ = ds.split("eth", "test").num_agents, ds.split("univ", "test").num_agents
    assert summary["agents"] == {"eth": n_eth, "univ": n_univ}
    preds = read_predictions(out)
    assert preds.pred.shape == (n_eth + n_univ, 20, 12, 2)
    assert preds.metadata["dataset_hash"] == ds.content_hash
    assert preds.metadata["imputer"]["name"] == "linear"
    # the predictions are the pipeline's: linear fill then constant velocity (+ noise)
    h = fill_linear(ds.split("eth", "test").arrays["obs"], ds.split("eth", "test").arrays["valid"])
    assert np.abs(preds.pred[:n_eth].mean(axis=1)[:, 0] - (2 * h[:, -1] - h[:, -2])).max() < 0.5

    rc, stdout, _ = _run(capsys, "evaluate", str(out), "--dataset", str(dataset), "--json")
    assert rc == 0
    result = json.loads(stdout)
    assert sorted(result["folds"]) == ["eth", "univ"]
    for fold in ("eth", "univ"):
        direct = _direct(ds, fold, out)
        got = result["folds"][fold]
        assert got["num_agents"] == direct["num_agents"]
        for key in ("min_ade", "min_fde", "median_ade", "ego_min_ade", "det_min_fde"):
            assert got[key] == pytest.approx(direct[key], abs=1e-9)
        for label, sl in direct["slices"].items():
            assert got["slices"][label]["count"] == sl["count"]
            assert got["slices"][label]["min_ade"] == pytest.approx(sl["min_ade"])
    assert result["average"]["min_ade"] == pytest.approx(
        (result["folds"]["eth"]["min_ade"] + result["folds"]["univ"]["min_ade"]) / 2)
    assert result["all_folds"] is False and result["ignored_rows"] == 0

    # same seed -> same bytes
    again = tmp_path / "again.npz"
    _run(capsys, "predict", "--imputer", "linear", "--predictor", "evalplug_mod:NoisyCV",
         "--dataset", str(dataset), "--fold", "eth", "--fold", "univ", "--seed", "3",
         "--out", str(again), "--json")
    assert again.read_bytes() == out.read_bytes()

    # --fold selects one fold; the other's rows are ignored and counted
    rc, stdout, err = _run(capsys, "evaluate", str(out), "--dataset", str(dataset),
                           "--fold", "univ")
    assert rc == 0 and "univ" in stdout and "minADE" in stdout
    assert f"{result['folds']['univ']['min_ade']:.3f}" in stdout
    assert f"ignored {n_eth} prediction rows" in err


def test_evaluate_is_order_free_and_table(dataset: Path, tmp_path: Path, capsys) -> None:
    ds = Dataset.open(dataset)
    sd = ds.split("hotel", "test")
    rng = np.random.default_rng(0)
    pred = rng.normal(size=(sd.num_agents, 20, 12, 2)) + sd.arrays["gt_fut"][:, None]
    perm = rng.permutation(sd.num_agents)
    keys = {k: np.asarray(v)[perm] for k, v in sd.agent_keys().items()}
    path = write_predictions(tmp_path / "p.npz", keys, pred[perm])
    rc, stdout, _ = _run(capsys, "evaluate", str(path), "--dataset", str(dataset), "--json")
    got = json.loads(stdout)["folds"]["hotel"]
    ade, fde = min_ade_fde(pred, sd.arrays["gt_fut"])
    assert got["min_ade"] == pytest.approx(ade.mean()) and got["min_fde"] == pytest.approx(
        fde.mean())
    rc, stdout, _ = _run(capsys, "evaluate", str(path), "--dataset", str(dataset))
    assert rc == 0 and stdout.splitlines()[1].split()[:3] == ["fold", "agents", "minADE"]
    assert stdout.splitlines()[3].split()[:3] == ["hotel", str(sd.num_agents),
                                                   f"{ade.mean():.3f}"]


def _error(capsys, *argv: str) -> str:
    rc, stdout, err = _run(capsys, *argv)
    assert rc == 2 and stdout == ""
    assert err.count("\n") == 1 and err.startswith("t2fpv-bench: error: ")
    return err


def test_evaluate_errors(dataset: Path, tmp_path: Path, capsys) -> None:
    ds = Dataset.open(dataset)
    sd = ds.split("eth", "test")
    keys = {k: np.asarray(v) for k, v in sd.agent_keys().items()}
    n = sd.num_agents
    pred = np.zeros((n, 20, 12, 2), np.float32)
    ev = ("evaluate", "--dataset", str(dataset))

    p = write_predictions(tmp_path / "missing.npz", {k: v[1:] for k, v in keys.items()},
                          pred[1:])
    assert "1 of" in _error(capsys, *ev[:1], str(p), *ev[1:])
    p = write_predictions(tmp_path / "k5.npz", keys, pred[:, :5])
    assert "K=5" in _error(capsys, *ev[:1], str(p), *ev[1:])
    p = write_predictions(tmp_path / "hash.npz", keys, pred, {"dataset_hash": "0" * 64})
    assert "made for dataset" in _error(capsys, *ev[:1], str(p), *ev[1:])
    stray = {k: v.copy() for k, v in keys.items()}
    stray["raw_file"] = stray["raw_file"].astype("<U40")
    stray["raw_file"][0] = "elsewhere.txt"
    p = write_predictions(tmp_path / "stray.npz", stray, pred)
    assert "not in a test split" in _error(capsys, *ev[:1], str(p), *ev[1:])
    assert "not found" in _error(capsys, *ev[:1], str(tmp_path / "nope.npz"), *ev[1:])
    # bigger than twice a float64 K=20 file of the whole test set
    total = sum(ds.split(f, "test").num_agents for f in FOLDS)
    big = tmp_path / "big.npz"
    write_predictions(big, keys, pred)
    with open(big, "ab") as fh:
        fh.write(b"\0" * (2 * total * 20 * 12 * 2 * 8 * 2 + 17 * 1024**2))
    assert "bound" in _error(capsys, *ev[:1], str(big), *ev[1:])


def test_predict_with_corrector(dataset: Path, tmp_path: Path, capsys) -> None:
    plain, shifted = tmp_path / "plain.npz", tmp_path / "shifted.npz"
    common = ("predict", "--dataset", str(dataset), "--fold", "zara1", "--imputer", "smooth",
              "--predictor", "evalplug_mod:NoisyCV", "--json")
    assert _run(capsys, *common, "--out", str(plain))[0] == 0
    assert _run(capsys, *common, "--corrector", "evalplug_mod:Shift", "--out", str(shifted))[0] == 0
    a, b = read_predictions(plain), read_predictions(shifted)
    # the corrector runs before smoothing and the predictor: a constant shift carries through
    np.testing.assert_allclose(b.pred, a.pred + 1.0, atol=1e-4)
    assert b.metadata["corrector"]["name"] == "shift" and a.metadata["corrector"] is None


def test_predict_errors(dataset: Path, tmp_path: Path, capsys) -> None:
    base = ("predict", "--dataset", str(dataset), "--fold", "eth", "--out", str(tmp_path / "x"))
    err = _error(capsys, *base, "--imputer", "nonexistent", "--predictor", "evalplug_mod:NoisyCV")
    assert "nonexistent" in err
    err = _error(capsys, *base, "--imputer", "linear", "--predictor", "evalplug_mod:Learned")
    assert "trainable" in err and "--weights" in err and "t2fpv-bench run" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("k", [21, 40, 19])
def test_evaluate_refuses_any_k_but_20_in_a_subprocess(dataset: Path, tmp_path: Path,
                                                        k: int) -> None:
    import os
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    sd = Dataset.open(dataset).split("eth", "test")
    keys = {k_: np.asarray(v) for k_, v in sd.agent_keys().items()}
    gt = np.asarray(sd.arrays["gt_fut"])

    def evaluate(path: Path) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "t2fpv_bench", "evaluate", str(path), "--dataset",
             str(dataset), "--json"], cwd=repo, capture_output=True, text=True, timeout=600,
            env={**os.environ, "PYTHONPATH": str(repo)})

    # K exact copies of the ground truth: with more samples minADE could only drop
    many = write_predictions(tmp_path / f"k{k}.npz", keys, np.repeat(gt[:, None], k, axis=1))
    before = many.read_bytes()
    done = evaluate(many)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == (f"t2fpv-bench: error: {many}: 'pred' has K={k} samples per agent, "
                           "expected K=20\n")
    assert many.read_bytes() == before
    ok = write_predictions(tmp_path / "k20.npz", keys, np.repeat(gt[:, None], 20, axis=1))
    done = evaluate(ok)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["folds"]["eth"]["min_ade"] == pytest.approx(0.0, abs=1e-6)


def test_slice_table_is_one_row_per_fold_and_slice_under_plain_headers() -> None:
    from t2fpv_bench.evaluation import evaluation_table
    from t2fpv_bench.metrics import SLICES

    def summary(base: float) -> dict:
        return {"num_agents": 10, "min_ade": base, "min_fde": 2 * base, "median_ade": base,
                "median_fde": base, "ego_min_ade": base, "ego_min_fde": base,
                "det_min_ade": base, "det_min_fde": base,
                "slices": {lab: {"count": i + 1, "min_ade": base + i, "min_fde": base + 10 * i}
                           for i, (lab, _, _) in enumerate(SLICES)}}

    result = {"dataset": {"content_hash": "ab" * 32, "source": "sim"}, "predictions": "p.npz",
              "split": "test", "k": 20, "folds": {"eth": summary(1.0), "hotel": summary(2.0)},
              "average": summary(1.5), "all_folds": False}
    _, slices = evaluation_table(result)
    assert list(slices.columns) == ["fold", "missing history", "agents", "minADE", "minFDE"]
    n = len(SLICES)
    assert len(slices.rows) == 3 * n
    assert [r[0] for r in slices.rows[:n]] == ["eth"] + [""] * (n - 1)
    assert slices.rows[2 * n][0] == "average"
    third = slices.rows[n + 2]  # hotel, the third slice
    assert third == ["", SLICES[2][0], 3, 2.0 + 2, 2.0 + 20]
    assert max(len(line) for line in slices.text().splitlines()) <= 80
