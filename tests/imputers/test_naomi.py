"""NAOMI imputer: architecture, agreement of the vectorised decoding with a literal per-agent
transcription of the reference's ``sample`` loop, what it keeps, its two loss paths, the
teacher-forcing schedule, the options, and that a short training lowers the imputation error."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from t2fpv_bench.api import TrainingSpec
from t2fpv_bench.batch import TrainingBatch
from t2fpv_bench.imputers.naomi import NAOMIImputer
from t2fpv_bench.interp import fill_linear
from t2fpv_bench.nn import count_parameters
from t2fpv_bench.registry import load_plugin
from t2fpv_bench.testing import check_imputer, make_batch
from t2fpv_bench.training.loop import StageSettings


def _lin(i: int, o: int) -> int:
    return i * o + o


def _gru(i: int, h: int, layers: int) -> int:
    return sum(3 * h * ((i if k == 0 else h) + h) + 6 * h for k in range(layers))


def _model(dtype: torch.dtype = torch.float64, seed: int = 0, **kw) -> NAOMIImputer:
    torch.manual_seed(seed)
    return NAOMIImputer(**kw).to(dtype).eval()


def _batch(dtype: torch.dtype = torch.float64, seed: int = 0, **kw):
    kw = {"num_scenes": 4, "agents_per_scene": 5, "missing_rate": 0.5, **kw}
    return make_batch(seed=seed, training=True, **kw).to_torch(dtype=dtype)


def _ade(hist: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    return (hist - gt).norm(dim=-1).mean(dim=1).mean()


# ---------------------------------------------------------------------------- architecture


def test_parameter_count() -> None:
    single = _gru(2, 64, 2) + _gru(3, 64, 2) + _lin(128, 64) + _lin(64, 2)
    assert count_parameters(NAOMIImputer()) == single == 84_610
    assert count_parameters(NAOMIImputer(resolutions=2)) == single + _lin(128, 64) + _lin(64, 2)


def test_conforms_and_rejects_bad_options() -> None:
    assert load_plugin("imputer", "naomi") is NAOMIImputer  # defaults: test_builtins_conformance
    check_imputer(NAOMIImputer(resolutions=2, extra_mask=0.2))
    for bad in ({"resolutions": 0}, {"resolutions": 4}, {"extra_mask": 1.0},
                {"extra_mask": -0.1}, {"hidden_size": 0}, {"coords": "mean"}):
        with pytest.raises(ValueError, match="NAOMI"):
            NAOMIImputer(**bad)


def test_training_spec() -> None:
    spec = NAOMIImputer.training_spec
    assert spec == TrainingSpec(optimizer="Adam", lr=1e-3, weight_decay=0.0, epochs=50,
                                grad_clip=10.0, lr_schedule=((25, 0.1),), select_from=33)
    assert spec.lr_at(24) == pytest.approx(1e-3) and spec.lr_at(25) == pytest.approx(1e-4)


# ---------------------------------------------------------------------------- decoding


def _literal_decode(m: NAOMIImputer, pos: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
    """The reference's ``sample`` for one agent at a time: single-step GRU calls, the
    ``curr_p`` / ``next_p`` scan, a dict of backward states (recomputed in full after each
    imputation when there are several resolutions)."""
    hid, layers = m.hidden_size, m.num_layers
    highest = 2 ** (m.resolutions - 1)
    out = []
    for a in range(pos.shape[0]):
        data = [torch.cat([known[a, t : t + 1].to(pos.dtype), pos[a, t]]) for t in range(8)]

        def back(data):
            hb = {8: pos.new_zeros(layers, 1, hid)}
            h = hb[8]
            for t in range(7, 0, -1):
                _, h = m.back_gru(data[t][None, None], h)
                hb[t] = h
            return hb

        hb = back(data)
        _, h = m.gru(data[0][1:][None, None], pos.new_zeros(layers, 1, hid))
        curr = 0
        while curr < 7:
            if data[curr + 1][0] == 1:
                curr += 1
                _, h = m.gru(data[curr][1:][None, None], h)
                continue
            nxt = curr + 1
            while nxt < 8 and data[nxt][0] == 0:
                nxt += 1
            step = 1
            while curr + 2 * step <= nxt and step <= highest:
                step *= 2
            step //= 2
            dec = m.decoders[int(math.log2(step))]
            value = dec(torch.cat([h[-1, 0], hb[curr + 2 * step][-1, 0]])[None])[0]
            data[curr + step] = torch.cat([pos.new_ones(1), value])
            if m.resolutions > 1:
                hb = back(data)
        out.append(torch.stack([d[1:] for d in data]))
    return torch.stack(out)


def _random_patterns(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Walks with every kind of gap: missing first / last steps, long holes, 0-8 valid."""
    rng = np.random.default_rng(seed)
    valid = rng.random((n, 8)) < rng.uniform(0.1, 0.9, (n, 1))
    valid[:8] = np.eye(8, dtype=bool)  # single valid points everywhere
    valid[8] = False
    valid[9] = True
    xy = 10 + np.cumsum(rng.normal(0.0, 0.5, (n, 8, 2)), axis=1)
    filled = np.nan_to_num(fill_linear(np.where(valid[..., None], xy, np.nan), valid))
    return torch.as_tensor(filled), torch.as_tensor(valid)


@pytest.mark.parametrize("resolutions", [1, 2, 3])
def test_vectorised_decoding_equals_per_agent_loop(resolutions: int) -> None:
    m = _model(resolutions=resolutions, seed=resolutions)
    pos, known = _random_patterns(60, seed=resolutions)
    with torch.no_grad():
        fast = m.decode(pos, known)
        slow = _literal_decode(m, pos, known)
    assert torch.allclose(fast, slow, atol=1e-6, rtol=0)
    assert torch.equal(fast[known], pos[known])
    # steps after the last valid point are the model's, not the linear extrapolation
    tail = ~known[:, 7] & known.any(dim=1)
    assert (fast[tail, 7] - pos[tail, 7]).norm(dim=-1).min() > 1e-3


def test_impute_keeps_observed_and_ego_and_first_extrapolation() -> None:
    m = _model(torch.float32)
    batch = _batch(torch.float32, missing_rate=0.6, min_valid=3)
    out = m.impute(batch.inference())
    valid = batch.valid
    assert out.shape == (batch.num_agents, 8, 2) and out.dtype == torch.float32
    assert torch.isfinite(out).all()
    assert torch.equal(out[valid], batch.obs[valid])  # bit-exact
    assert torch.equal(out[batch.is_ego], batch.obs[batch.is_ego])
    full = valid.all(dim=1)
    assert full.any() and torch.equal(out[full], batch.obs[full])
    # a missing step 0 is never imputed: it keeps the linear extrapolation
    filled = torch.as_tensor(fill_linear(batch.obs.numpy(), valid.numpy()), dtype=torch.float32)
    first = ~valid[:, 0]
    assert first.any() and torch.equal(out[first, 0], filled[first, 0])
    # and the decoding really imputes the other missing points
    later = ~valid[:, 1:]
    assert (out[:, 1:][later] - filled[:, 1:][later]).norm(dim=-1).min() > 1e-4


def test_impute_deterministic_and_input_untouched() -> None:
    batch = _batch(torch.float32).inference()
    obs = batch.obs.clone()
    a = _model(torch.float32, seed=3).impute(batch)
    b = _model(torch.float32, seed=3).impute(batch)
    assert torch.equal(a, b)
    assert torch.equal(batch.obs.isnan(), obs.isnan())
    assert torch.equal(torch.nan_to_num(batch.obs), torch.nan_to_num(obs))


# ---------------------------------------------------------------------------- loss


def test_loss_paths_teacher_forcing_on_and_off() -> None:
    m = _model().train()
    batch = _batch(missing_rate=0.5)
    m.teacher_forcing = False
    off = m.loss(batch)
    imputed = m.impute(batch.inference())
    assert off.item() == pytest.approx(_ade(imputed, batch.gt_hist).item(), abs=1e-9)
    off.backward()
    assert m.decoders[0][0].weight.grad.abs().sum() > 0  # gradients flow through decoding
    m.zero_grad()
    m.teacher_forcing = True
    on = m.loss(batch)
    assert abs(on.item() - off.item()) > 1e-3
    # teacher forcing predicts every step from the ground truth, observed ones included
    complete = _batch(missing_rate=0.0)
    on = m.loss(complete)
    on.backward()
    for p in (m.gru.weight_ih_l0, m.back_gru.weight_ih_l0, m.decoders[0][0].weight):
        assert p.grad.abs().sum() > 0
    m.zero_grad()
    m.teacher_forcing = False
    off = m.loss(complete)  # nothing to impute: the loss is the detections' own error
    assert off.item() == pytest.approx(_ade(complete.obs, complete.gt_hist).item(), abs=1e-9)
    assert off.item() != pytest.approx(on.item(), abs=1e-3)
    assert not off.requires_grad or all(
        p.grad is None or not p.grad.any() for p in m.parameters()
    )


def test_teacher_forced_loss_is_ade_of_next_step_predictions() -> None:
    m = _model().train()
    batch = _batch()
    known = batch.valid
    pos = torch.as_tensor(np.nan_to_num(fill_linear(batch.obs.numpy(), known.numpy())))
    loss = m.loss(batch)
    # literal: forward GRU over the GT, x_{t+1} from [f_t, b_{t+2}], x_0 from the input
    preds = [pos[:, 0]]
    h = None
    back = m.backward_states(pos, known)
    for t in range(7):
        out, h = m.gru(batch.gt_hist[:, t][None], h)
        preds.append(m.decoders[0](torch.cat([out[0], back[t + 2]], dim=-1)))
    expected = _ade(torch.stack(preds, dim=1), batch.gt_hist)
    assert loss.item() == pytest.approx(expected.item(), abs=1e-9)


@pytest.mark.parametrize("epochs, off_from", [(50, 33), (5, 4), (2, 2), (1, 1)])
def test_on_epoch_start_follows_scaled_schedule(epochs: int, off_from: int) -> None:
    m = NAOMIImputer()
    flags = []
    for epoch in range(1, epochs + 1):
        m.on_epoch_start(epoch, epochs)
        flags.append(m.teacher_forcing)
    assert flags == [e < off_from for e in range(1, epochs + 1)]
    # selection starts exactly when teacher forcing stops
    assert StageSettings.from_spec(NAOMIImputer.training_spec, epochs).select_from == off_from


def test_resolutions_two_builds_trains_and_imputes() -> None:
    m = _model(resolutions=2).train()
    batch = _batch(missing_rate=0.7, min_valid=2)
    single = _model(resolutions=1).train()
    tf = m.loss(batch)
    tf.backward()
    assert m.decoders[1][0].weight.grad.abs().sum() > 0  # the coarse decoder is trained
    assert tf.item() > single.loss(batch).item()  # its error term adds to the faithful ADE
    m.teacher_forcing = False
    m.zero_grad()
    m.loss(batch).backward()
    assert m.decoders[1][0].weight.grad.abs().sum() > 0
    out = m.eval().impute(batch.inference())
    assert torch.isfinite(out).all() and torch.equal(out[batch.valid], batch.obs[batch.valid])


def test_extra_mask() -> None:
    m = _model(extra_mask=0.3).train()
    batch = _batch(num_scenes=50, missing_rate=0.2)
    torch.manual_seed(5)
    mask = m.training_mask(batch.valid, batch.is_ego)
    torch.manual_seed(5)
    assert torch.equal(mask, m.training_mask(batch.valid, batch.is_ego))
    assert torch.equal(mask[batch.is_ego], batch.valid[batch.is_ego])
    assert not (mask & ~batch.valid).any()
    kept = mask.sum(dim=1)
    assert ((kept >= 3) | torch.all(mask == batch.valid, dim=1)).all()
    det = ~batch.is_ego
    hidden = (batch.valid & ~mask)[det].sum() / batch.valid[det].sum()
    assert 0.2 < hidden.item() < 0.35
    # training losses see the extra holes; evaluation does not mask
    m.teacher_forcing = False
    plain = _model(extra_mask=0.0).train()
    plain.teacher_forcing = False
    assert m.loss(batch).item() > plain.loss(batch).item()
    assert m.eval().loss(batch).item() == pytest.approx(plain.eval().loss(batch).item())


def test_extra_mask_boundary_row_left_with_exactly_the_minimum(monkeypatch) -> None:
    """A row left with exactly MIN_VALID = 3 valid points keeps the extra holes; one left with
    2 keeps its own pattern; the ego is never masked (hand-made draws)."""
    valid = torch.ones(4, 8, dtype=torch.bool)
    valid[3, 5:] = False  # 5 valid points
    is_ego = torch.tensor([False, False, True, False])
    hide = torch.zeros(4, 8, dtype=torch.bool)
    hide[0, :5] = True  # 8 - 5 = 3 left: exactly the minimum
    hide[1, :6] = True  # 2 left: too few
    hide[2, :6] = True  # the ego
    hide[3, :2] = True  # 5 - 2 = 3 left
    draws = torch.where(hide, 0.0, 0.99)
    monkeypatch.setattr(torch, "rand", lambda *a, **k: draws.clone())
    mask = _model(extra_mask=0.5).training_mask(valid, is_ego)
    assert mask.sum(dim=1).tolist() == [3, 8, 8, 3]
    assert torch.equal(mask[0], ~hide[0]) and torch.equal(mask[3], valid[3] & ~hide[3])


# ---------------------------------------------------------------------------- coords


def test_coords_origin_hand_computed() -> None:
    pos = torch.arange(48, dtype=torch.float64).reshape(3, 8, 2)
    known = torch.zeros(3, 8, dtype=torch.bool)
    known[0, [1, 4]] = True  # mean of steps 1 and 4; last = step 4
    known[1, 7] = True
    rel = _model(coords="relative").origin(pos, known)
    last = _model(coords="last").origin(pos, known)
    assert rel.shape == (3, 1, 2)
    assert rel[:, 0].tolist() == [[5.0, 6.0], [30.0, 31.0], [0.0, 0.0]]
    assert last[:, 0].tolist() == [[8.0, 9.0], [30.0, 31.0], [0.0, 0.0]]
    assert not _model().origin(pos, known).any()  # faithful: the world frame


@pytest.mark.parametrize("coords", ["relative", "last"])
def test_coords_make_imputation_and_loss_translation_invariant(coords: str) -> None:
    shift = torch.tensor([250.0, -130.0], dtype=torch.float64)
    batch = _batch(missing_rate=0.5, min_valid=3)
    moved = TrainingBatch(batch.obs + shift, batch.valid, batch.heading, batch.is_ego,
                          batch.scene_start, batch.gt_hist + shift, batch.gt_fut + shift)
    m = _model(coords=coords).train()
    a, b = m.impute(batch.inference()), m.impute(moved.inference())
    assert torch.allclose(b - shift, a, atol=1e-9)
    assert torch.equal(b[batch.valid], moved.obs[batch.valid])  # observed points kept
    for tf in (True, False):
        m.teacher_forcing = tf
        assert m.loss(moved).item() == pytest.approx(m.loss(batch).item(), rel=1e-9)
    assert _model(coords=coords).get_config()["coords"] == coords
    # the faithful frame is where in the world the scene lies
    f = _model()
    assert not torch.allclose(f.impute(moved.inference()) - shift, f.impute(batch.inference()),
                              atol=1e-3)


# ---------------------------------------------------------------------------- training


def _walks(n: int, seed: int) -> TrainingBatch:
    """Straight walks near the origin at 1.3 m/s, noisy detections, random holes, ego rows."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-np.pi, np.pi, n)
    vel = 1.3 * 0.4 * np.stack([np.cos(heading), np.sin(heading)], -1)
    gt = rng.uniform(-3, 3, (n, 1, 2)) + np.arange(20)[None, :, None] * vel[:, None]
    valid = rng.random((n, 8)) > 0.45
    valid[np.arange(n)[:, None], np.argsort(rng.random((n, 8)), axis=1)[:, :3]] = True
    is_ego = np.arange(n) % 4 == 0
    valid[is_ego] = True
    noise = rng.normal(0, 0.1, (n, 8, 2)) * ~is_ego[:, None, None]
    obs = np.where(valid[..., None], gt[:, :8] + noise, np.nan)
    return TrainingBatch(obs, valid, np.zeros((n, 8)), is_ego, np.arange(0, n + 1, 4),
                         gt[:, :8], gt[:, 8:]).to_torch()


def test_short_training_lowers_missing_point_error() -> None:
    torch.manual_seed(0)
    m = NAOMIImputer().train()
    m.teacher_forcing = False
    train, held = _walks(64, seed=1), _walks(128, seed=2)
    miss = ~held.valid

    def missing_error() -> float:
        with torch.no_grad():
            out = m.eval().impute(held.inference())
        m.train()
        return (out - held.gt_hist).norm(dim=-1)[miss].mean().item()

    before = missing_error()
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    losses = []
    for _ in range(30):
        opt.zero_grad()
        loss = m.loss(train)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 10.0)
        opt.step()
        losses.append(loss.item())
    after = missing_error()
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])
    assert after < 0.3 * before
