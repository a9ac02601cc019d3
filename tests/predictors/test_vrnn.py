"""VRNN predictor: architecture, loss and sampling against a literal re-statement of the reference
algorithm, the quirk options, seeding, training progress.  Behaviour shared with A-VRNN (options,
seeding, training) is tested on both classes here; the graph is tested in test_avrnn.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from t2fpv_bench.api import TrainingSpec
from t2fpv_bench.batch import SceneBatch
from t2fpv_bench.nn import count_parameters
from t2fpv_bench.predictors.avrnn import AVRNNPredictor
from t2fpv_bench.predictors.vrnn import (
    VRNNPredictor,
    displacements,
    draw_noise,
    keyed_noise,
)
from t2fpv_bench.registry import load_plugin
from t2fpv_bench.testing import filled_history, make_batch

BOTH = [VRNNPredictor, AVRNNPredictor]


def _lin(i: int, o: int) -> int:
    return i * o + o


def _mlp(sizes: list[int]) -> int:
    """Linear + LayerNorm + leaky ReLU stack, the last layer linear."""
    n = sum(_lin(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    return n + sum(2 * s for s in sizes[1:-1])


def _gru_layer(i: int, h: int) -> int:
    return 3 * h * (i + h) + 6 * h


#: The reference MLPs' output sizes: each holds a LayerNorm of that size that is never applied.
UNUSED_LAYERNORMS = 2 * (96 + 48 + 48 + 96 + 4)


def vrnn_parameters() -> int:
    """Parameter count of the reference layout, block by block (without the unused norms)."""
    return (
        _mlp([2, 96, 96])  # f_x
        + _mlp([192, 96, 64, 48])  # encoder
        + _mlp([96, 96, 64, 48])  # prior
        + _mlp([24, 96, 96])  # f_z
        + _mlp([192, 96, 64, 4])  # decoder
        + _gru_layer(192, 96) + _gru_layer(96, 96)  # GRU(192, 96, 2 layers)
    )


def test_parameter_count() -> None:
    model = VRNNPredictor()
    assert count_parameters(model) == vrnn_parameters() == 233_540
    assert count_parameters(model) + UNUSED_LAYERNORMS == 234_124  # the reference's count


def test_training_spec() -> None:
    assert VRNNPredictor.training_spec == TrainingSpec(
        optimizer="AdamW", lr=1e-5, weight_decay=0.01, epochs=100, grad_clip=10.0
    )


def test_registered() -> None:  # the kit runs on it in tests/test_builtins_conformance.py
    assert load_plugin("predictor", "vrnn") is VRNNPredictor


def test_displacements_start_at_zero() -> None:
    seq = torch.tensor([[[1.0, 2.0], [2.0, 2.5], [4.0, 2.5]]])
    np.testing.assert_allclose(displacements(seq)[0].numpy(), [[0, 0], [1, 0.5], [2, 0]])


# ------------------------------------------------------------------ the reference, literally


def reference_observe(m, disp, eps, refine=None):
    """The reference model's forward: cat inputs, nn.GRU per step; KL and NLL summed over steps
    of their batch means.  ``refine(h_top, t)`` is A-VRNN's graph step.  Returns (kld, nll, h)."""
    a, steps, _ = disp.shape
    x = disp.transpose(0, 1)
    h = disp.new_zeros(2, a, 96)
    kld = nll = 0.0
    for t in range(steps):
        f_x = m.f_x(x[t])
        q = m.enc(torch.cat([f_x, h[-1]], 1))
        mu_q, lv_q = q[:, :24], q[:, 24:]
        p = m.prior(torch.cat([h[-1]], 1))
        mu_p, lv_p = p[:, :24], p[:, 24:]
        z = eps[t].mul(torch.exp(lv_q * 0.5)).add(mu_q)
        f_z = m.f_z(z)
        d = m.dec(torch.cat([f_z, h[-1]], 1))
        mu_x, lv_x = d[:, :2], d[:, 2:]
        _, h = m.rnn(torch.cat([f_x, f_z], 1).unsqueeze(0), h)
        if refine is not None:
            h = torch.stack([h[0], refine(h[-1], t)])
        x1 = torch.sum(lv_p - lv_q, dim=1)
        x2 = torch.sum(torch.exp(lv_q - lv_p), dim=1)
        x3 = torch.sum((mu_q - mu_p).pow(2) / torch.exp(lv_p), dim=1)
        kld = kld + torch.mean(0.5 * (x1 - 24 + x2 + x3))
        n1 = torch.sum((x[t] - mu_x).pow(2) / torch.exp(lv_x), dim=1)
        nll = nll + torch.mean(0.5 * (n1 + 2 * np.log(2 * np.pi) + torch.sum(lv_x, dim=1)))
    return kld, nll, h


def reference_inference(m, h, last, eps, refine=None):
    """The reference's sampling: h repeated sample-major, 12 prior steps with the decoder mean.

    ``eps`` [12, kb, A, 24]; ``refine(h_top, pos)`` A-VRNN's graph step on the repeated rows.
    Returns positions [kb, A, 12, 2]."""
    steps, kb, a, _ = eps.shape
    h = h.repeat(1, kb, 1)
    pos = last.repeat(kb, 1)
    out = []
    for t in range(steps):
        p = m.prior(torch.cat([h[-1]], 1))
        z = eps[t].reshape(kb * a, 24).mul(torch.exp(p[:, 24:] * 0.5)).add(p[:, :24])
        f_z = m.f_z(z)
        mean = m.dec(torch.cat([f_z, h[-1]], 1))[:, :2]
        pos = mean + pos
        out.append(pos)
        _, h = m.rnn(torch.cat([m.f_x(mean), f_z], 1).unsqueeze(0), h)
        if refine is not None:
            h = torch.stack([h[0], refine(h[-1], pos)])
    return torch.stack(out, dim=1).view(kb, a, steps, 2)


def setup(num_scenes: int = 3, agents=3, seed: int = 0, dtype=torch.float64):
    batch = make_batch(num_scenes=num_scenes, agents_per_scene=agents, training=True, seed=seed)
    hist = torch.as_tensor(filled_history(batch), dtype=dtype)
    return batch.to_torch(dtype=dtype), hist


@pytest.mark.parametrize("steps", [8, 20])
def test_loss_and_gradient_match_reference_algorithm(steps: int) -> None:
    torch.manual_seed(3)
    m = VRNNPredictor().double()
    batch, hist = setup()
    seq = torch.cat([hist, batch.gt_fut], dim=1)[:, :steps]
    disp = displacements(seq)
    eps = torch.rand(steps, hist.shape[0], 24, dtype=torch.float64)

    kld, nll, (h0, h1) = m.observe(disp, seq, eps)
    ours = kld + nll
    grads = torch.autograd.grad(ours, list(m.parameters()))
    r_kld, r_nll, r_h = reference_observe(m, disp, eps)
    ref = r_kld + r_nll
    ref_grads = torch.autograd.grad(ref, list(m.parameters()))

    assert kld.item() == pytest.approx(r_kld.item(), rel=1e-10)
    assert nll.item() == pytest.approx(r_nll.item(), rel=1e-10)
    torch.testing.assert_close(torch.stack([h0, h1]), r_h, rtol=1e-10, atol=1e-12)
    for (pname, _), g, r in zip(m.named_parameters(), grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-8, atol=1e-10, msg=pname)


# rollout_rows 7: the 54 rollout rows in 8 blocks of 6-7 (a block boundary inside a sample
# catches a block reading another row's state, position or noise)
@pytest.mark.parametrize("rollout_rows", [VRNNPredictor.rollout_rows, 7])
def test_predict_matches_reference_algorithm(rollout_rows: int) -> None:
    torch.manual_seed(4)
    m = VRNNPredictor().double().eval()
    m.rollout_rows = rollout_rows
    batch, hist = setup()
    a, k, seed = hist.shape[0], 6, 11
    pred = m.predict(batch.inference(), hist, k=k, seed=seed)

    eps_hist = keyed_noise(hist, seed, 8 * 24, "uniform").view(a, 8, 24).transpose(0, 1)
    gen = torch.Generator().manual_seed(seed)
    eps = torch.rand(12, k, a, 24, generator=gen).double()  # one batch of K
    with torch.no_grad():
        _, _, h = reference_observe(m, displacements(hist), eps_hist)
        expected = reference_inference(m, h, hist[:, -1], eps)
    torch.testing.assert_close(pred, expected.permute(1, 0, 2, 3), rtol=1e-9, atol=1e-9)
    # the cumulative positions are the reference's last point + cumsum of the means
    steps = torch.diff(pred, dim=2, prepend=hist[:, None, -1:].expand(-1, k, -1, -1))
    torch.testing.assert_close(hist[:, None, None, -1] + steps.cumsum(2), pred)


# ------------------------------------------------------------------ options


@pytest.mark.parametrize("cls", BOTH)
def test_train_on_future_option(cls) -> None:
    """Faithful training never reads the future; ``train_on_future`` fits it (20 steps)."""
    batch, hist = setup(dtype=torch.float32)
    moved = type(batch)(**{**batch.__dict__, "gt_fut": batch.gt_fut + 1.0})

    def loss(option: bool, b) -> float:
        torch.manual_seed(0)
        m = cls(train_on_future=option)
        torch.manual_seed(5)
        return m.loss(b, hist).item()

    assert loss(False, batch) == loss(False, moved)
    assert loss(True, batch) != pytest.approx(loss(True, moved), rel=1e-4)
    assert loss(True, batch) != pytest.approx(loss(False, batch), rel=1e-4)

    # with the option, the loss is the 20-step teacher-forced pass over history + GT future
    torch.manual_seed(0)
    m = cls(train_on_future=True)
    torch.manual_seed(5)
    got = m.loss(batch, hist)
    torch.manual_seed(5)
    seq = torch.cat([hist, batch.gt_fut], dim=1)
    eps = torch.rand(20, hist.shape[0], 24)
    graph = m._graph(batch.scene_start, hist.shape[0], hist.device)
    kld, nll, _ = m.observe(displacements(seq), seq, eps, graph)
    torch.testing.assert_close(got, kld + nll)


@pytest.mark.parametrize("cls", BOTH)
@pytest.mark.parametrize("noise", ["uniform", "gaussian"])
def test_noise_option_drives_training_noise(cls, noise: str) -> None:
    """The training loss uses uniform [0, 1) (faithful) or N(0, 1) reparameterisation noise."""
    batch, hist = setup(dtype=torch.float32)
    torch.manual_seed(0)
    m = cls(noise=noise)
    torch.manual_seed(7)
    got = m.loss(batch, hist)
    torch.manual_seed(7)
    draw = torch.rand if noise == "uniform" else torch.randn
    eps = draw(8, hist.shape[0], 24)
    graph = m._graph(batch.scene_start, hist.shape[0], hist.device)
    kld, nll, _ = m.observe(displacements(hist), hist, eps, graph)
    torch.testing.assert_close(got, kld + nll)
    assert set(m.last_loss_terms) == {"kld", "nll"}


def test_noise_distributions() -> None:
    u = draw_noise((20000,), "uniform", torch.Generator().manual_seed(0))
    g = draw_noise((20000,), "gaussian", torch.Generator().manual_seed(0))
    assert 0.0 <= u.min() and u.max() < 1.0 and abs(u.mean() - 0.5) < 0.01
    assert g.min() < -2.5 and abs(g.mean()) < 0.03 and abs(g.std() - 1) < 0.03
    hist = torch.randn(500, 8, 2)
    ku, kg = keyed_noise(hist, 1, 192, "uniform"), keyed_noise(hist, 1, 192, "gaussian")
    assert 0.0 <= ku.min() and ku.max() < 1.0
    assert abs(ku.mean() - 0.5) < 0.005 and abs(ku.var() * 12 - 1) < 0.02
    assert abs(kg.mean()) < 0.01 and abs(kg.std() - 1) < 0.01
    with pytest.raises(ValueError, match="noise"):
        VRNNPredictor(noise="normal")


def test_keyed_noise_follows_the_agent() -> None:
    """Each row's history-pass noise depends on that row's history and the seed only."""
    hist = torch.randn(6, 8, 2)
    full = keyed_noise(hist, 3, 192, "uniform")
    order = torch.tensor([4, 1, 5])
    torch.testing.assert_close(keyed_noise(hist[order], 3, 192, "uniform"), full[order],
                               rtol=0, atol=0)
    assert not torch.equal(keyed_noise(hist, 4, 192, "uniform"), full)
    other = hist.clone()
    other[2, 3, 0] += 1e-3
    changed = (keyed_noise(other, 3, 192, "uniform") != full).any(dim=1)
    assert changed.tolist() == [False, False, True, False, False, False]
    # rows are not correlated with each other
    corr = np.corrcoef(full.numpy())
    assert np.abs(corr[~np.eye(6, dtype=bool)]).max() < 0.3


def test_predict_uses_the_noise_option() -> None:
    """Uniform noise is non-negative, so z >= mu; Gaussian noise moves the samples both ways."""
    torch.manual_seed(0)
    m = VRNNPredictor().eval()
    _, hist = setup(dtype=torch.float32)
    scene = make_batch(3, 3, seed=0).to_torch()
    u = m.predict(scene, hist, k=64, seed=1)
    m.noise = "gaussian"
    g = m.predict(scene, hist, k=64, seed=1)
    assert (u - g).abs().max() > 1e-3
    assert g.std(dim=1).mean() > u.std(dim=1).mean()  # N(0,1) spreads more than U[0,1)


# ------------------------------------------------------------------ inference behaviour


@pytest.mark.parametrize("cls", BOTH)
def test_predict_shape_anchor_and_seeding(cls) -> None:
    torch.manual_seed(0)
    m = cls().eval()
    batch, hist = setup(dtype=torch.float32)
    scene = batch.inference()
    a = hist.shape[0]
    p1 = m.predict(scene, hist, k=20, seed=5)
    assert p1.shape == (a, 20, 12, 2) and p1.dtype == torch.float32
    assert torch.isfinite(p1).all()
    assert (p1[:, :, 0] - hist[:, None, -1]).norm(dim=-1).max() < 3.0
    torch.testing.assert_close(m.predict(scene, hist, k=20, seed=5), p1, rtol=0, atol=0)
    p2 = m.predict(scene, hist, k=20, seed=6)
    assert (p2 - p1).abs().max() > 1e-3
    assert (p1[:, 0] - p1[:, 1]).abs().max() > 1e-4  # the samples differ
    for k in (1, 3, 7):
        assert m.predict(scene, hist, k=k, seed=5).shape == (a, k, 12, 2)
    state = torch.random.get_rng_state()
    torch.manual_seed(123)
    torch.testing.assert_close(m.predict(scene, hist, k=20, seed=5), p1, rtol=0, atol=0)
    torch.random.set_rng_state(state)
    empty = SceneBatch(scene.obs[:0], scene.valid[:0], scene.heading[:0], scene.is_ego[:0],
                       torch.zeros(1, dtype=torch.int64))
    assert m.predict(empty, hist[:0], k=4).shape == (0, 4, 12, 2)


@pytest.mark.parametrize("cls", BOTH)
def test_rollout_blocks_do_not_change_the_samples(cls) -> None:
    """The rollout steps its rows in blocks of about ``rollout_rows`` (whole samples for
    A-VRNN): any block size gives the samples of one block holding every row.  Catches a block
    that takes another row's state, position, noise or (A-VRNN) graph, and uneven last blocks."""
    torch.manual_seed(0)
    m = cls().double().eval()
    batch, hist = setup(num_scenes=4, agents=(1, 4))
    scene, a = batch.inference(), hist.shape[0]
    m.rollout_rows = 10**9
    whole = m.predict(scene, hist, k=7, seed=3)
    for rows in (1, 5, 2 * a + 1, 3 * a):  # A-VRNN: 1, 1, 2 and 3 samples per block
        m.rollout_rows = rows
        torch.testing.assert_close(m.predict(scene, hist, k=7, seed=3), whole, rtol=1e-12,
                                   atol=1e-12, msg=f"rollout_rows={rows}")


@pytest.mark.parametrize("cls", BOTH)
def test_predict_leaves_its_inputs_unchanged(cls) -> None:
    """The fast paths compute in place on fresh tensors only: the caller's history (which
    ``as_tensor`` shares, not copies) is left as it was."""
    torch.manual_seed(0)
    m = cls().eval()
    batch, hist = setup(dtype=torch.float32)
    scene = batch.inference()
    array = hist.numpy().copy()
    before = array.copy()
    m.predict(scene, array, k=4, seed=1)
    m.predict(scene, torch.from_numpy(array), k=4, seed=1)
    np.testing.assert_array_equal(array, before)


def test_vrnn_agents_do_not_interact() -> None:
    """VRNN predicts every agent from its own history alone."""
    torch.manual_seed(0)
    m = VRNNPredictor().eval()
    batch, hist = setup(dtype=torch.float32)
    scene = batch.inference()
    p = m.predict(scene, hist, k=8, seed=2)
    moved = hist.clone()
    moved[4] += torch.tensor([0.3, -0.2])
    moved[4, -1] += 0.2  # also changes its displacements
    q = m.predict(scene, moved, k=8, seed=2)
    others = torch.arange(hist.shape[0]) != 4
    torch.testing.assert_close(q[others], p[others], rtol=0, atol=1e-6)
    assert (q[4] - p[4]).abs().max() > 1e-3


@pytest.mark.parametrize("cls", BOTH)
def test_training_loss_decreases(cls) -> None:
    """A few dozen AdamW steps on constant-velocity walkers lower the loss."""
    torch.manual_seed(0)
    m = cls()
    batch = make_batch(num_scenes=4, agents_per_scene=3, training=True, seed=2,
                       det_noise=0.0, missing_rate=0.0).to_torch()
    t = torch.arange(20, dtype=torch.float32)[None, :, None]
    velocity = torch.randn(batch.num_agents, 1, 2, generator=torch.Generator().manual_seed(1))
    seq = batch.gt_hist[:, :1] + 0.5 * velocity * t  # constant velocity
    batch = type(batch)(**{**batch.__dict__, "gt_hist": seq[:, :8], "gt_fut": seq[:, 8:]})
    opt = torch.optim.AdamW(m.parameters(), lr=2e-3, weight_decay=0.01)
    losses = []
    for _ in range(40):
        opt.zero_grad()
        loss = m.loss(batch, seq[:, :8])
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 10.0)
        opt.step()
        losses.append(loss.item())
    assert np.isfinite(losses).all()
    assert np.mean(losses[-5:]) < np.mean(losses[:5]) - 0.5 * abs(np.mean(losses[:5]))
    assert math.isfinite(m.last_loss_terms["nll"])
