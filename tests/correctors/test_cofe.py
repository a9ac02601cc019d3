"""CoFE corrector: architecture, agreement with the reference algorithm, what it keeps,
its loss, and the faithful (detached) versus e2e gradient flow into the predictor."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from t2fpv_bench.correctors.cofe import CoFE
from t2fpv_bench.nn import count_parameters
from t2fpv_bench.predictors.sgnet import SGNetPredictor
from t2fpv_bench.registry import load_plugin
from t2fpv_bench.testing import check_corrector, filled_history, make_batch


def _lin(i: int, o: int) -> int:
    return i * o + o


def _expected_parameters(layer_norm: bool) -> int:
    ln = (lambda n: 2 * n) if layer_norm else (lambda n: 0)
    gru2 = 2 * (3 * 96 * (96 + 96) + 6 * 96)  # GRU(96, 96, 2 layers)
    return (
        _lin(2, 96) + ln(96) + _lin(96, 96)  # MLP1 2 -> 96 -> 96
        + _lin(192, 96) + ln(96) + _lin(96, 64) + ln(64) + _lin(64, 96)  # MLP2
        + _lin(96, 64) + ln(64) + _lin(64, 96) + ln(96) + _lin(96, 2)  # MLP3
        + 2 * gru2
    )


def _setup(dtype=torch.float32, missing_rate: float = 0.4, seed: int = 0):
    batch = make_batch(num_scenes=3, agents_per_scene=4, missing_rate=missing_rate,
                       training=True, seed=seed)
    hist = torch.as_tensor(filled_history(batch), dtype=dtype)
    return batch.to_torch(dtype=dtype), hist


@pytest.mark.parametrize("layer_norm, count", [(True, 277_538), (False, 276_706)])
def test_parameter_count(layer_norm: bool, count: int) -> None:
    assert count_parameters(CoFE(layer_norm=layer_norm)) == _expected_parameters(layer_norm)
    assert count_parameters(CoFE(layer_norm=layer_norm)) == count


def test_registered_and_conforms() -> None:
    assert load_plugin("corrector", "cofe") is CoFE
    check_corrector(CoFE(mode="e2e"))  # the defaults: tests/test_builtins_conformance.py
    with pytest.raises(ValueError, match="mode"):
        CoFE(mode="joint")


def _reference_refine(c: CoFE, hist: torch.Tensor) -> torch.Tensor:
    """The reference's train/infer_correction loop (time-major, cat, nn.GRU per step)."""
    x = hist.permute(1, 0, 2)  # [T, A, 2]
    rel = torch.zeros_like(x)
    rel[1:] = x[1:] - x[:-1]
    h = torch.zeros(2, x.shape[1], 96, dtype=x.dtype)
    for t in range(8):
        emb = torch.cat([c.f_offset(rel[t]), h[-1]], 1)
        _, h = c.corr_rnn(c.corr_enc(emb).unsqueeze(0), h)
    samples = torch.zeros_like(x)
    for t in range(8):
        d = c.corr_dec(h[-1])
        samples[t] = d
        _, h = c.corr_dec_rnn(c.f_offset(d).unsqueeze(0), h)
    return (torch.cumsum(samples, dim=0) + x[0]).permute(1, 0, 2)


def test_refine_matches_reference_algorithm() -> None:
    torch.manual_seed(0)
    c = CoFE().double()
    _, hist = _setup(dtype=torch.float64)
    disp, absolute = c.refine(hist)
    torch.testing.assert_close(absolute, _reference_refine(c, hist), rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(torch.diff(absolute, dim=1), disp[:, 1:], rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(absolute[:, 0], hist[:, 0] + disp[:, 0])


def test_correct_replaces_only_missing_points() -> None:
    torch.manual_seed(0)
    c = CoFE()
    batch, hist = _setup()
    out = c.correct(batch.inference(), hist)
    keep = batch.valid | batch.is_ego[:, None]
    assert torch.equal(out[keep], hist[keep])  # observed points and the ego: bit-identical
    assert torch.equal(out[batch.is_ego], hist[batch.is_ego])
    missing = ~keep
    assert missing.sum() > 5
    _, absolute = c.refine(hist)
    torch.testing.assert_close(out[missing], absolute[missing])
    assert (out[missing] - hist[missing]).abs().min() > 0


def test_loss_is_sum_over_steps_of_rmse() -> None:
    torch.manual_seed(0)
    c = CoFE()
    batch, hist = _setup()
    loss, corrected = c.loss(batch, hist)
    disp, _ = c.refine(hist)
    gt = batch.gt_hist.numpy()
    gt_disp = np.concatenate([np.zeros_like(gt[:, :1]), np.diff(gt, axis=1)], axis=1)
    err = disp.detach().numpy() - gt_disp
    expected = sum(np.sqrt(np.mean(err[:, t] ** 2)) for t in range(8))  # all agents, ego too
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    torch.testing.assert_close(corrected, c.correct(batch.inference(), hist))


@pytest.mark.parametrize("mode", ["faithful", "e2e"])
def test_predictor_gradient_reaches_cofe_only_in_e2e(mode: str) -> None:
    torch.manual_seed(0)
    c = CoFE(mode=mode)
    p = SGNetPredictor(k_train=3)
    batch, hist = _setup()
    c_loss, corrected = c.loss(batch, hist)
    assert corrected.requires_grad == (mode == "e2e")
    p.loss(batch, corrected).backward(retain_graph=True)
    grads = [q.grad for q in c.parameters()]
    if mode == "faithful":
        assert all(g is None for g in grads)
    else:
        assert sum(float(g.abs().sum()) for g in grads if g is not None) > 0
    assert float(p.regressor.weight.grad.abs().sum()) > 0  # the predictor trains either way
    c.zero_grad(set_to_none=True)
    c_loss.backward()  # CoFE's own loss always trains it
    assert sum(float(q.grad.abs().sum()) for q in c.parameters()) > 0


def test_training_loss_decreases() -> None:
    torch.manual_seed(0)
    c = CoFE()
    batch, hist = _setup(seed=3)
    opt = torch.optim.AdamW(c.parameters(), lr=1e-3, weight_decay=0.01)
    losses = []
    for _ in range(30):
        opt.zero_grad()
        loss, _ = c.loss(batch, hist)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(c.parameters(), 10.0)
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
