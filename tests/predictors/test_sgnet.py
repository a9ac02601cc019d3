"""SGNet-CVAE predictor: architecture, loss against a literal re-statement of the reference
algorithm, seeding, no ground truth at inference, training progress."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from t2fpv_bench.batch import SceneBatch
from t2fpv_bench.nn import count_parameters
from t2fpv_bench.predictors.sgnet import SGNetPredictor, motion_features, stepwise_targets
from t2fpv_bench.registry import load_plugin
from t2fpv_bench.testing import filled_history, make_batch


def _lin(i: int, o: int) -> int:
    return i * o + o


def _gru(i: int, h: int) -> int:
    return 3 * h * (i + h) + 6 * h


def _expected_parameters(layer_norm: bool) -> int:
    """Parameter count of the reference layout, layer by layer."""
    ln = (lambda n: 2 * n) if layer_norm else (lambda n: 0)

    def block(i: int, o: int) -> int:  # Linear [+ LayerNorm] + ReLU
        return _lin(i, o) + ln(o)

    def gauss(i: int) -> int:  # i -> 128 -> 64 -> 64
        return _lin(i, 128) + ln(128) + _lin(128, 64) + ln(64) + _lin(64, 64)

    return (
        block(4, 96)  # feature extractor
        + _lin(96, 2)  # regressor
        + 2 * block(24, 1)  # goal attentions
        + block(96, 24) + block(24, 96)  # enc_to_goal_hidden, goal_hidden_to_traj
        + block(128, 96) + block(96, 96)  # cvae_to_dec_hidden, enc_to_dec_hidden
        + block(24, 24) + block(96, 96)  # goal_hidden_to_input, dec_hidden_to_input
        + 2 * block(24, 24)  # goal_to_enc, goal_to_dec
        + _gru(120, 96) + _gru(24, 24) + _gru(120, 96)  # encoder, goal, decoder cells
        + block(4, 48)  # node_future_encoder_h
        + 2 * _gru(2, 48)  # bidirectional target encoder
        + gauss(96) + gauss(192)  # prior, posterior
    )


@pytest.mark.parametrize("layer_norm, count", [(True, 246_616), (False, 244_596)])
def test_parameter_count(layer_norm: bool, count: int) -> None:
    model = SGNetPredictor(layer_norm=layer_norm)
    assert count_parameters(model) == _expected_parameters(layer_norm) == count


def test_registered_and_conforms() -> None:
    assert load_plugin("predictor", "sgnet") is SGNetPredictor  # kit: test_builtins_conformance


def test_motion_features_and_targets() -> None:
    hist = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [6.0, 1.0],
                          [6.0, 1.0], [7.0, 1.0], [7.0, 2.0], [9.0, 2.0]]])
    feats = motion_features(hist)
    vel = np.array([[0, 0], [1, 0], [2, 0], [3, 1], [0, 0], [1, 0], [0, 1], [2, 0]], float)
    acc = np.diff(vel, axis=0, prepend=vel[:1])
    np.testing.assert_allclose(feats[0].numpy(), np.concatenate([vel, acc], axis=1))

    fut = torch.arange(24, dtype=torch.float32).view(1, 12, 2) + 10
    t = stepwise_targets(hist, fut)
    assert t.shape == (1, 8, 12, 2)
    seq = torch.cat([hist, fut], dim=1)[0]
    for step in (0, 3, 7):
        np.testing.assert_allclose(t[0, step].numpy(), (seq[step + 1 : step + 13] - seq[step]))


def _setup(num_scenes: int = 3, agents: int = 3, seed: int = 0, dtype=torch.float64):
    batch = make_batch(num_scenes=num_scenes, agents_per_scene=agents, training=True, seed=seed)
    hist = torch.as_tensor(filled_history(batch), dtype=dtype)
    return batch.to_torch(dtype=dtype), hist


def _reference(m: SGNetPredictor, hist, targets, eps, prior: bool = False):
    """The reference trainer + model, step by step (cat inputs, nn.GRUCell, all K with autograd).

    Returns (loss, decoder offsets of every encoder step [A, 8, 12, K, 2]).
    """
    a, k = hist.shape[0], eps.shape[2]
    rel = torch.zeros_like(hist)
    rel[:, 1:] = hist[:, 1:] - hist[:, :-1]
    acc = torch.zeros_like(hist)
    acc[:, 1:] = rel[:, 1:] - rel[:, :-1]
    raw = torch.cat([rel, acc], dim=-1)
    traj_input = m.feature_extractor(raw)
    goal_for_enc = hist.new_zeros(a, 24)
    h = hist.new_zeros(a, 96)
    all_goal, all_dec, total_kld = [], [], 0.0
    for t in range(8):
        h = m.traj_enc_cell(torch.cat([traj_input[:, t], goal_for_enc], 1), h)
        gh = m.enc_to_goal_hidden(h)
        goal_input = hist.new_zeros(a, 24)
        goal_list, goal_traj = [], []
        for _ in range(12):
            gh = m.goal_cell(goal_input, gh)
            goal_input = m.goal_hidden_to_input(gh)
            goal_list.append(gh)
            goal_traj.append(m.regressor(m.goal_hidden_to_traj(gh)))
        goal_for_dec = [m.goal_to_dec(g) for g in goal_list]
        gfe = torch.stack([m.goal_to_enc(g) for g in goal_list], dim=1)
        attn = F.softmax(m.enc_goal_attn(torch.tanh(gfe)).squeeze(-1), dim=1).unsqueeze(1)
        goal_for_enc = torch.bmm(attn, gfe).squeeze(1)
        all_goal.append(torch.stack(goal_traj, dim=1))
        dec_hidden = m.enc_to_dec_hidden(h)
        zp = m.p_z_x(dec_hidden)
        mu_p, lv_p = zp[:, :32], zp[:, 32:]
        if prior:
            mu, lv = mu_p, lv_p
        else:
            init = m.node_future_encoder_h(raw[:, t])
            init = torch.stack([init, torch.zeros_like(init)], dim=0)
            _, th = m.gt_goal_encoder(targets[:, t], init)
            th = th.permute(1, 0, 2).reshape(-1, 96)
            zq = m.q_z_xy(torch.cat([dec_hidden, th], dim=-1))
            mu, lv = zq[:, :32], zq[:, 32:]
            kld = 0.5 * (lv.exp() / lv_p.exp() + (mu_p - mu).pow(2) / lv_p.exp() - 1 + (lv_p - lv))
            total_kld = total_kld + torch.clamp(kld.sum(-1).mean(), min=0.001)
        z = mu.unsqueeze(1).repeat(1, k, 1) + eps[:, t] * torch.exp(0.5 * lv).unsqueeze(1).repeat(
            1, k, 1)
        dh = m.cvae_to_dec_hidden(torch.cat([dec_hidden.unsqueeze(1).repeat(1, k, 1), z], -1))
        dh = dh.view(-1, 96)
        steps = []
        for s in range(12):
            gdi = hist.new_zeros(a, 12, 24)
            gdi[:, s:] = torch.stack(goal_for_dec[s:], dim=1)
            da = F.softmax(m.dec_goal_attn(torch.tanh(gdi)).squeeze(-1), dim=1).unsqueeze(1)
            gdi = torch.bmm(da, gdi).squeeze(1).unsqueeze(1).repeat(1, k, 1).view(-1, 24)
            dh = m.dec_cell(torch.cat([gdi, m.dec_hidden_to_input(dh)], dim=-1), dh)
            steps.append(m.regressor(dh).view(-1, k, 2))
        all_dec.append(torch.stack(steps, dim=1))  # [A, 12, K, 2]
    goal = torch.stack(all_goal, dim=1)
    dec = torch.stack(all_dec, dim=1)  # [A, 8, 12, K, 2]
    goal_ades = torch.sum(torch.sqrt(torch.sum((goal - targets) ** 2, -1)), -1).mean(-1)
    x_pred = dec.permute(3, 0, 1, 2, 4)
    dec_ades, _ = torch.sum(torch.sqrt(torch.sum((x_pred - targets) ** 2, -1)), -1).mean(-1).min(0)
    return goal_ades.sum() / 12 + dec_ades.sum() / 12 + total_kld, dec


@pytest.mark.parametrize("layer_norm", [True, False])
def test_loss_and_gradient_match_reference_algorithm(layer_norm: bool) -> None:
    torch.manual_seed(3)
    m = SGNetPredictor(layer_norm=layer_norm).double()
    batch, hist = _setup()
    targets = stepwise_targets(hist, batch.gt_fut)
    eps = torch.randn(hist.shape[0], 8, 5, 32, dtype=torch.float64)

    ours = m.loss_terms(hist, targets, eps)
    grads = torch.autograd.grad(ours, list(m.parameters()), allow_unused=True)
    ref, _ = _reference(m, hist, targets, eps)
    ref_grads = torch.autograd.grad(ref, list(m.parameters()), allow_unused=True)

    assert ours.item() == pytest.approx(ref.item(), rel=1e-10)
    for (pname, _), g, r in zip(m.named_parameters(), grads, ref_grads, strict=True):
        g = torch.zeros(1) if g is None else g
        r = torch.zeros(1) if r is None else r
        torch.testing.assert_close(g, r, rtol=1e-7, atol=1e-9, msg=pname)


def test_predict_matches_reference_algorithm() -> None:
    torch.manual_seed(4)
    m = SGNetPredictor(layer_norm=False).double().eval()
    batch, hist = _setup()
    k, seed = 6, 11
    pred = m.predict(batch.inference(), hist, k=k, seed=seed)
    eps = torch.randn(hist.shape[0], k, 32, generator=torch.Generator().manual_seed(seed))
    eps = eps.double()[:, None].expand(-1, 8, -1, -1)
    targets = hist.new_zeros(hist.shape[0], 8, 12, 2)  # unused with the prior
    with torch.no_grad():
        _, dec = _reference(m, hist, targets, eps, prior=True)
    expected = hist[:, -1, None, None, :] + dec[:, -1].permute(0, 2, 1, 3)
    torch.testing.assert_close(pred, expected, rtol=1e-9, atol=1e-9)


def test_uniform_goal_attention_with_layer_norm() -> None:
    """Reference quirk: LayerNorm over the size-1 score axis makes the attention uniform."""
    torch.manual_seed(0)
    m = SGNetPredictor(layer_norm=True)
    goals = torch.randn(5, 12, 24)
    torch.testing.assert_close(m._attend(goals), goals.mean(dim=1))
    plain = SGNetPredictor(layer_norm=False)
    with torch.no_grad():
        plain.enc_goal_attn[0].bias.fill_(0.5)
    assert not torch.allclose(plain._attend(goals), goals.mean(dim=1))


@pytest.mark.parametrize("layer_norm", [True, False])
def test_encode_last_is_the_last_step_of_the_full_encoding(layer_norm: bool) -> None:
    """The test path computes the decoder heads of the last encoder step only."""
    torch.manual_seed(2)
    m = SGNetPredictor(layer_norm=layer_norm).eval()
    _, hist = _setup(num_scenes=4, dtype=torch.float32)
    with torch.no_grad():
        full = m._encode(hist)
        dec_hidden, goal_gi = m._encode_last(hist)
    assert dec_hidden.shape == (hist.shape[0], 96) and goal_gi.shape == (hist.shape[0], 12, 288)
    torch.testing.assert_close(dec_hidden, full.dec_hidden[:, -1], rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(goal_gi, full.goal_gi[:, -1], rtol=1e-6, atol=1e-7)


def test_fast_decoder_matches_autograd_decoder() -> None:
    torch.manual_seed(1)
    m = SGNetPredictor()
    h0 = torch.randn(300, 7, 96)  # 2100 rows: several chunks
    goal_gi = torch.randn(300, 12, 288)
    with torch.no_grad():
        slow = m._decode(h0, goal_gi)
    torch.testing.assert_close(m._decode_fast(h0, goal_gi), slow, rtol=1e-5, atol=1e-5)


def test_predict_shape_anchor_and_seeding() -> None:
    torch.manual_seed(0)
    m = SGNetPredictor().eval()
    batch, hist = _setup(dtype=torch.float32)
    scene = batch.inference()
    assert isinstance(scene, SceneBatch)
    a = hist.shape[0]
    p1 = m.predict(scene, hist, k=20, seed=5)
    assert p1.shape == (a, 20, 12, 2) and p1.dtype == torch.float32
    assert torch.isfinite(p1).all()
    # absolute positions: an untrained model's first step lies near the last history point
    assert (p1[:, :, 0] - hist[:, None, -1]).norm(dim=-1).max() < 2.0
    torch.testing.assert_close(m.predict(scene, hist, k=20, seed=5), p1, rtol=0, atol=0)
    p2 = m.predict(scene, hist, k=20, seed=6)
    assert (p2 - p1).abs().max() > 1e-3
    assert m.predict(scene, hist, k=3, seed=5).shape == (a, 3, 12, 2)
    # seeding is local: the global RNG state neither matters nor changes
    state = torch.random.get_rng_state()
    torch.manual_seed(123)
    torch.testing.assert_close(m.predict(scene, hist, k=20, seed=5), p1, rtol=0, atol=0)
    torch.random.set_rng_state(state)


def test_predict_uses_only_the_given_history() -> None:
    """Inference gets a SceneBatch (no GT); the output depends on the history alone."""
    torch.manual_seed(0)
    m = SGNetPredictor().eval()
    batch, hist = _setup(dtype=torch.float32)
    scene = batch.inference()
    with pytest.raises(AttributeError):
        _ = scene.gt_fut
    p = m.predict(scene, hist, k=4, seed=0)
    blank = SceneBatch(scene.obs * float("nan"), scene.valid, scene.heading, scene.is_ego,
                       scene.scene_start)
    torch.testing.assert_close(m.predict(blank, hist, k=4, seed=0), p, rtol=0, atol=0)


def test_target_history_option() -> None:
    """``input`` builds the past part of the targets from the given history, ``gt`` from GT."""
    batch, _ = _setup(dtype=torch.float32)
    noisy = batch.gt_hist + 0.3 * torch.randn(batch.gt_hist.shape,
                                              generator=torch.Generator().manual_seed(1))

    def loss(option: str, history) -> float:
        torch.manual_seed(0)
        m = SGNetPredictor(target_history=option)
        torch.manual_seed(9)
        return m.loss(batch, history).item()

    assert loss("input", batch.gt_hist) == loss("gt", batch.gt_hist)
    assert loss("input", noisy) != pytest.approx(loss("gt", noisy), rel=1e-4)
    with pytest.raises(ValueError, match="target_history"):
        SGNetPredictor(target_history="future")


def test_training_loss_decreases() -> None:
    torch.manual_seed(0)
    m = SGNetPredictor(k_train=5)
    batch, hist = _setup(num_scenes=3, agents=3, seed=2, dtype=torch.float32)
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3, weight_decay=0.01)
    losses = []
    for _ in range(30):
        opt.zero_grad()
        loss = m.loss(batch, hist)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 10.0)
        opt.step()
        losses.append(loss.item())
    assert np.isfinite(losses).all()
    assert np.mean(losses[-5:]) < 0.6 * np.mean(losses[:5])
    assert set(m.last_loss_terms) == {"goal", "dec", "kld"}
