"""The worked examples in docs/plugins.md are real code: the plugins pass the conformance kit,
and the predictions-file example writes a file that scores as `predict` scores the same model."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.evaluation import evaluate, predict
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.testing import check_imputer, check_predictor, make_batch
from t2fpv_bench.weights import read_weights

DOC = Path(__file__).resolve().parents[1] / "docs" / "plugins.md"


PREDICTIONS_EXAMPLE = "# predictions_example.py"
WEIGHTS_EXAMPLE = "# weights_example.py"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def _doc_namespace() -> dict:
    # the test block imports the package; the predictions example is a script of its own
    code = [b for b in _blocks() if "my_plugins" not in b
            and not b.startswith((PREDICTIONS_EXAMPLE, WEIGHTS_EXAMPLE))]
    assert len(code) == 2
    ns: dict = {"__name__": "docs_plugins_example"}
    for block in code:
        exec(compile(block, str(DOC), "exec"), ns)  # noqa: S102 - our own documentation
    return ns


def test_documented_plugins_conform_and_work() -> None:
    ns = _doc_namespace()
    imputer, predictor = ns["NearestImputer"], ns["ResidualPredictor"]
    check_imputer(imputer)
    check_predictor(predictor)
    # nearest really fills from the nearest valid step
    batch = make_batch(3, 3, 0.5, seed=1)
    out = imputer().impute(batch)
    steps = np.arange(8)
    for a in range(batch.num_agents):
        valid_steps = steps[batch.valid[a]]
        nearest = valid_steps[np.argmin(np.abs(steps[:, None] - valid_steps[None]), axis=1)]
        np.testing.assert_array_equal(out[a], batch.obs[a][nearest])
    # the trainable predictor's loss is a differentiable scalar on a TrainingBatch
    model = predictor()
    train = make_batch(4, 3, 0.3, seed=2, training=True).to_torch()
    loss = model.loss(train, torch.as_tensor(imputer().impute(train.to_numpy()),
                                             dtype=torch.float32))
    loss.backward()
    assert loss.ndim == 0 and model.net[0].weight.grad is not None


def test_documented_predictions_file_example_scores_like_predict(tiny_ds, tmp_path,
                                                                  monkeypatch) -> None:
    (block,) = [b for b in _blocks() if b.startswith(PREDICTIONS_EXAMPLE)]
    code = block.replace('"data/t2fpv-eth"', repr(str(tiny_ds)))
    assert code != block
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(DOC), "exec"), {"__name__": "docs_predictions_example"})  # noqa: S102
    ds = Dataset.open(tiny_ds)
    mine = evaluate(tmp_path / "my-method.npz", ds)
    assert mine["all_folds"] and mine["metadata"]["method"] == "constant velocity"
    # the same model as a plugin (linear imputer + constant velocity), through predict
    predict(ds, "linear", "tests.support:ConstantVelocity", out=tmp_path / "cv.npz")
    ref = evaluate(tmp_path / "cv.npz", ds)
    for fold in FOLDS:
        for metric in ("min_ade", "min_fde", "det_min_ade", "ego_min_fde"):
            assert mine["folds"][fold][metric] == pytest.approx(ref["folds"][fold][metric],
                                                                rel=1e-6, abs=1e-6)


def test_documented_weights_example_writes_a_loadable_file(tmp_path, monkeypatch) -> None:
    ns = _doc_namespace()
    (block,) = [b for b in _blocks() if b.startswith(WEIGHTS_EXAMPLE)]
    torch.manual_seed(5)
    published = ns["ResidualPredictor"](hidden=32, latent=8).state_dict()
    monkeypatch.chdir(tmp_path)
    exec(compile(block, str(DOC), "exec"), {**ns, "published_state_dict": published})  # noqa: S102
    weights = read_weights(tmp_path / "eth.pt")
    assert weights.fold == "eth" and weights.config("predictor") == {"hidden": 32, "latent": 8}
    model = ns["ResidualPredictor"]()
    weights.load_into("predictor", model)
    assert all(torch.equal(model.state_dict()[k], v) for k, v in published.items())
