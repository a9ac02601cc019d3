"""Built-in imputers: linear = fill_linear; smooth = Holt smoothing after the linear fill."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from t2fpv_bench.api import Imputer
from t2fpv_bench.batch import SceneBatch
from t2fpv_bench.imputers import LinearImputer, SmoothImputer, holt_smooth
from t2fpv_bench.interp import fill_linear
from t2fpv_bench.testing import make_batch


def _batch(rng: np.random.Generator, n: int = 50) -> SceneBatch:
    """Scenes of 5 agents (ego first) with 40 % of the detection points missing."""
    return make_batch(n // 5, 5, 0.4, seed=int(rng.integers(2**31)))


def _holt_loop(x: np.ndarray, alpha: float = 0.5, beta: float = 0.5) -> np.ndarray:
    out = np.zeros_like(x, dtype=np.float64)
    for i in range(x.shape[0]):
        for d in range(x.shape[2]):
            level = x[i, 0, d]
            trend = 0.0
            out[i, 0, d] = level
            for t in range(1, x.shape[1]):
                prev = level
                level = alpha * x[i, t, d] + (1 - alpha) * (level + trend)
                trend = beta * (level - prev) + (1 - beta) * trend
                out[i, t, d] = level
    return out


def test_linear_is_fill_linear_and_keeps_observed() -> None:
    batch = _batch(np.random.default_rng(0))
    out = LinearImputer().impute(batch)
    np.testing.assert_array_equal(out, fill_linear(batch.obs, batch.valid))
    np.testing.assert_array_equal(out[batch.valid], batch.obs[batch.valid].astype(np.float64))
    assert np.isfinite(out).all()
    assert LinearImputer.name == "linear" and LinearImputer.keeps_observed
    assert issubclass(LinearImputer, Imputer)
    assert LinearImputer().postprocess(out) is out


def test_linear_on_torch_batch() -> None:
    batch = _batch(np.random.default_rng(1))
    out = LinearImputer().impute(batch.to_torch())
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32
    np.testing.assert_allclose(out.numpy(), fill_linear(batch.obs, batch.valid), atol=1e-5)


def test_holt_hand_computed() -> None:
    x = np.array([0.0, 2.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0])
    hist = np.stack([x, -x], axis=-1)[None]
    # level/trend by hand: (0,0) (1,.5) (2.75,1.125) (3.9375,1.15625) (2.546875,-0.1171875)
    # (1.21484375,-0.724609375) (0.2451171875,-0.84716796875) (-0.30102539,-0.69657898)
    expected = [0.0, 1.0, 2.75, 3.9375, 2.546875, 1.21484375, 0.2451171875, -0.301025390625]
    out = holt_smooth(hist)
    np.testing.assert_allclose(out[0, :, 0], expected, atol=1e-12)
    np.testing.assert_allclose(out[0, :, 1], -np.array(expected), atol=1e-12)


def test_holt_equals_loop_numpy_and_torch() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(64, 8, 2)) * 4
    ref = _holt_loop(x)
    np.testing.assert_allclose(holt_smooth(x), ref, atol=1e-12)
    t = holt_smooth(torch.tensor(x, dtype=torch.float64, requires_grad=True))
    assert isinstance(t, torch.Tensor) and t.requires_grad
    np.testing.assert_allclose(t.detach().numpy(), ref, atol=1e-12)
    np.testing.assert_allclose(_holt_loop(x, 0.3, 0.8), holt_smooth(x, 0.3, 0.8), atol=1e-12)
    # a straight line at constant speed is not kept (trend_0 = 0): every point is smoothed
    line = np.stack([np.arange(8.0), np.zeros(8)], axis=-1)[None]
    assert holt_smooth(line)[0, 0, 0] == 0.0
    assert not np.allclose(holt_smooth(line), line)


def test_smooth_imputer_order() -> None:
    batch = _batch(np.random.default_rng(3))
    imp = SmoothImputer()
    filled = imp.impute(batch)
    np.testing.assert_array_equal(filled, fill_linear(batch.obs, batch.valid))
    np.testing.assert_allclose(imp.postprocess(filled), _holt_loop(filled), atol=1e-12)
    assert SmoothImputer.name == "smooth" and not SmoothImputer.keeps_observed
    assert imp.get_config() == {"alpha": 0.5, "beta": 0.5}
    with pytest.raises(ValueError):
        SmoothImputer(alpha=0.0)


def test_smooth_imputer_uses_its_own_alpha_and_beta() -> None:
    # Holt by hand, alpha = 0.3, beta = 0.8, x = 0, 2, 2, 6 (level_0 = x_0, trend_0 = 0):
    # level_1 = 0.3*2 + 0.7*(0 + 0)          = 0.6      trend_1 = 0.8*0.6 + 0.2*0         = 0.48
    # level_2 = 0.3*2 + 0.7*(0.6 + 0.48)     = 1.356    trend_2 = 0.8*0.756 + 0.2*0.48    = 0.7008
    # level_3 = 0.3*6 + 0.7*(1.356 + 0.7008) = 3.23976
    x = np.zeros((1, 4, 2))
    x[0, :, 0] = [0.0, 2.0, 2.0, 6.0]
    x[0, :, 1] = [1.0, 1.0, 1.0, 1.0]
    imp = SmoothImputer(alpha=0.3, beta=0.8)
    assert imp.get_config() == {"alpha": 0.3, "beta": 0.8}
    out = imp.postprocess(x)
    np.testing.assert_allclose(out[0, :, 0], [0.0, 0.6, 1.356, 3.23976], atol=1e-12)
    np.testing.assert_allclose(out[0, :, 1], 1.0, atol=1e-12)  # a constant stays put
    torch_out = imp.postprocess(torch.tensor(x))
    np.testing.assert_allclose(torch_out.numpy()[0, :, 0], [0.0, 0.6, 1.356, 3.23976],
                               atol=1e-12)
