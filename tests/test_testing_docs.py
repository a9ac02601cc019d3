"""The worked example in docs/plugins.md is real code that passes the conformance kit."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import torch

from t2fpv_bench.testing import check_imputer, check_predictor, make_batch

DOC = Path(__file__).resolve().parents[1] / "docs" / "plugins.md"


def _doc_namespace() -> dict:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    code = [b for b in blocks if "my_plugins" not in b]  # the test block imports the package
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
