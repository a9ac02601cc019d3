"""A-VRNN predictor: graph block and parameter count, loss and sampling against a literal
re-statement of the reference (dense attention over the whole batch with a block adjacency),
scene isolation at inference.  Options, seeding and training progress are tested on both VRNN
classes in test_vrnn.py."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from t2fpv_bench.nn import count_parameters
from t2fpv_bench.predictors.avrnn import AVRNNPredictor, GraphAttention, scene_edges
from t2fpv_bench.predictors.vrnn import VRNNPredictor, displacements, keyed_noise
from t2fpv_bench.registry import load_plugin

from .test_vrnn import (
    UNUSED_LAYERNORMS,
    reference_inference,
    reference_observe,
    setup,
    vrnn_parameters,
)


def test_parameter_count() -> None:
    model = AVRNNPredictor()
    heads = 4 * (96 * 8 + 2 * 8)  # W and a of each 96 -> 8 head
    out_att = 32 * 96 + 2 * 96
    graph = heads + out_att + 2 * 96  # + BatchNorm1d(96)
    assert graph == 6_592 and count_parameters(model.graph) == graph
    assert count_parameters(model.lg) == 192 * 96 + 96 == 18_528
    assert count_parameters(model) == vrnn_parameters() + graph + 18_528 == 258_660
    assert count_parameters(model) + UNUSED_LAYERNORMS == 259_244  # the reference's count


def test_registered() -> None:  # the kit runs on it in tests/test_builtins_conformance.py
    assert load_plugin("predictor", "avrnn") is AVRNNPredictor


def test_scene_edges() -> None:
    i, j = scene_edges(torch.tensor([0, 2, 3, 6]))
    pairs = sorted(zip(i.tolist(), j.tolist(), strict=True))
    blocks = [(0, 2), (2, 3), (3, 6)]
    expected = sorted((a, b) for s, e in blocks for a in range(s, e) for b in range(s, e))
    assert pairs == expected
    assert i.tolist() == sorted(i.tolist())
    empty = scene_edges(torch.tensor([0]))
    assert empty[0].numel() == 0


# ------------------------------------------------------------------ the reference, literally


def _reference_gat_layer(layer, k: int, x, adj, concat: bool):
    """One head of the reference's dense GAT layer over all N rows of the batch."""
    w = layer.weight[k]
    a = layer.attn[k].view(-1, 1)
    f = w.shape[1]
    h = torch.mm(x, w)
    n = h.size()[0]
    a_input = torch.cat([h.repeat(1, n).view(n * n, -1), h.repeat(n, 1)], dim=1).view(n, -1, 2 * f)
    e = F.leaky_relu(torch.matmul(a_input, a).squeeze(2), 0.2)
    attention = torch.where(adj > 0, e, -9e15 * torch.ones_like(e))
    attention = F.softmax(attention, dim=1)
    h_prime = torch.matmul(attention, h)
    return F.elu(h_prime) if concat else h_prime


def reference_refine(m, h_top, pos, scene_start):
    """The reference's graph step: dense GAT on exp(-d / 1.2) within scenes, then lg."""
    n = h_top.shape[0]
    scene = torch.repeat_interleave(torch.arange(len(scene_start) - 1),
                                    torch.diff(torch.as_tensor(scene_start)))
    seq_adj = (scene[:, None] == scene[None, :]).to(h_top.dtype)
    dists = torch.sqrt(torch.sum((pos.unsqueeze(-2) - pos) ** 2, dim=-1))
    adj = torch.exp(-dists / 1.2) * seq_adj
    g = m.graph
    x = torch.cat([_reference_gat_layer(g.attentions, k, h_top, adj, True) for k in range(4)], 1)
    x = torch.tanh(g.bn(_reference_gat_layer(g.out_att, 0, x, adj, False)))
    assert x.shape == (n, 96)
    return m.lg(torch.cat([h_top, x], -1))


def _far_apart(batch, hist):
    """``hist`` with two agents moved out of their scene-mates' adjacency (2 km away:
    exp(-d / 1.2) is 0 in float64 too), one for the first four history steps only, one for the
    last four and so for the whole rollout: each step's adjacency differs, so a step given
    another step's or another row's adjacency is caught."""
    start = torch.as_tensor(batch.scene_start)
    big = [int(s) for s, e in zip(start[:-1], start[1:], strict=True) if e - s >= 2]
    assert len(big) >= 2, "the test needs two scenes of at least two agents"
    hist = hist.clone()
    hist[big[0] + 1, :4] += 2000.0
    hist[big[1] + 1, 4:] += 2000.0
    return hist


def _model(seed: int = 3):
    torch.manual_seed(seed)
    m = AVRNNPredictor().double()
    with torch.no_grad():  # non-trivial running statistics for the eval-mode BatchNorm
        m.graph.bn.running_mean.uniform_(-0.2, 0.2)
        m.graph.bn.running_var.uniform_(0.5, 2.0)
    return m


def test_loss_and_gradient_match_reference_algorithm() -> None:
    m = _model().train()
    batch, hist = setup(num_scenes=3, agents=(1, 4))
    hist = _far_apart(batch, hist)
    start = batch.scene_start
    disp = displacements(hist)
    eps = torch.rand(8, hist.shape[0], 24, dtype=torch.float64)
    graph = m._graph(start, hist.shape[0], hist.device)

    kld, nll, (h0, h1) = m.observe(disp, hist, eps, graph)
    ours = kld + nll
    grads = torch.autograd.grad(ours, list(m.parameters()))
    m2 = _model().train()  # the same weights and BatchNorm statistics
    r_kld, r_nll, r_h = reference_observe(
        m2, disp, eps, refine=lambda h, t: reference_refine(m2, h, hist[:, t], start))
    ref_grads = torch.autograd.grad(r_kld + r_nll, list(m2.parameters()))

    assert ours.item() == pytest.approx((r_kld + r_nll).item(), rel=1e-10)
    torch.testing.assert_close(torch.stack([h0, h1]), r_h, rtol=1e-9, atol=1e-11)
    for (pname, _), g, r in zip(m.named_parameters(), grads, ref_grads, strict=True):
        torch.testing.assert_close(g, r, rtol=1e-7, atol=1e-10, msg=pname)
    # training-mode BatchNorm statistics moved the same way (8 updates)
    torch.testing.assert_close(m.graph.bn.running_mean, m2.graph.bn.running_mean)


# rollout blocks of every sample (the default), of one and of three samples (3 + 3 + 2 of the
# 8); a block's graph with wrong row offsets or sizes, or noise of another block, would move
# its samples
@pytest.mark.parametrize("samples_per_block", [None, 1, 3])
def test_predict_matches_reference_algorithm(samples_per_block: int | None) -> None:
    """One history pass, then 4 batches of K / 4 samples, each sample's scene its own graph."""
    m = _model(4).eval()
    batch, hist = setup(num_scenes=3, agents=(1, 4))
    hist = _far_apart(batch, hist)
    if samples_per_block is not None:
        m.rollout_rows = samples_per_block * hist.shape[0] + 1
    start = batch.scene_start
    a, k, seed = hist.shape[0], 8, 11
    pred = m.predict(batch.inference(), hist, k=k, seed=seed)

    eps_hist = keyed_noise(hist, seed, 8 * 24, "uniform").view(a, 8, 24).transpose(0, 1)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        _, _, h = reference_observe(
            m, displacements(hist), eps_hist,
            refine=lambda hh, t: reference_refine(m, hh, hist[:, t], start))
        firsts = [torch.as_tensor(start[:-1]) + s * a for s in range(2)]
        rep = torch.cat(firsts + [torch.tensor([2 * a])])  # 2 sample-major copies per batch
        parts = []
        for _ in range(4):
            eps = torch.rand(12, 2, a, 24, generator=gen).double()
            parts.append(reference_inference(
                m, h, hist[:, -1], eps, refine=lambda hh, pos: reference_refine(m, hh, pos, rep)))
    expected = torch.cat(parts).permute(1, 0, 2, 3)
    torch.testing.assert_close(pred, expected, rtol=1e-9, atol=1e-9)


def test_adjacency_of_every_step_at_once() -> None:
    """The history pass takes every step's adjacency from one call on [N, T, 2] positions; each
    column is that step's own (a transposed or shifted step would be caught)."""
    m = AVRNNPredictor()
    edges = m._graph(torch.tensor([0, 2, 3, 7]), 7, None)
    pos = torch.randn(7, 8, 2, generator=torch.Generator().manual_seed(0)) * 60.0
    every = m.graph.adjacent(pos, edges)
    assert every.shape == (len(edges[0]), 8) and not every.all() and every.any()
    for t in range(8):
        assert torch.equal(every[:, t], m.graph.adjacent(pos[:, t], edges))


def _literal_attention(layer, x, i, j, keep):
    n, heads, f = x.shape[0], layer.heads, layer.out_size
    h = (x @ layer.weight.transpose(0, 1).reshape(x.shape[1], heads * f)).view(n, heads, f)
    e = F.leaky_relu((h * layer.attn[:, :f]).sum(-1)[i] + (h * layer.attn[:, f:]).sum(-1)[j], 0.2)
    e = torch.where(keep[:, None], e, e.new_tensor(-9e15))
    top = e.new_full((n, heads), -torch.inf).scatter_reduce(0, i[:, None].expand(-1, heads), e,
                                                            "amax")
    w = torch.exp(e - top[i])
    alpha = w / w.new_zeros(n, heads).index_add(0, i, w)[i]
    return h.new_zeros(n, heads, f).index_add(0, i, alpha[..., None] * h[j])


@pytest.mark.parametrize("heads, size", [(4, 8), (1, 96)])
def test_attention_layer_paths_agree(heads: int, size: int) -> None:
    """Without autograd the layer weights its messages in place; with autograd it does not: the
    same values, and edges given with or without their per-row counts agree (wrong counts would
    take the softmax maximum over another row's edges)."""
    torch.manual_seed(0)
    layer = GraphAttention(16, size, heads)
    i, j = scene_edges(torch.tensor([0, 1, 4, 6, 10]))
    x = torch.randn(10, 16) * 20.0  # scores of hundreds: a wrong maximum overflows exp
    keep = torch.rand(len(i)) > 0.3
    keep[i == j] = True
    counts = torch.bincount(i, minlength=10)
    with torch.no_grad():
        fast = layer(x, (i, j, counts), keep)
        untouched = x.clone()
        torch.testing.assert_close(layer(x, (i, j), keep), fast, rtol=0, atol=0)
    assert torch.equal(x, untouched)
    tracked = layer(x.requires_grad_(), (i, j, counts), keep)
    torch.testing.assert_close(tracked.detach(), fast, rtol=1e-6, atol=1e-6)
    # the edge-list formula literally (advanced indexing, scatter maximum), exactly: the fast
    # gathers and the segment maximum are the same arithmetic
    with torch.no_grad():
        torch.testing.assert_close(fast, _literal_attention(layer, x.detach(), i, j, keep),
                                   rtol=0, atol=0)
    # against a dense softmax over each row's kept scene-mates (float64)
    w, a = layer.weight.detach().double(), layer.attn.detach().double()
    h = torch.einsum("ni,kio->nko", x.detach().double(), w)
    e = F.leaky_relu(torch.einsum("nkf,kf->nk", h, a[:, :size])[i]
                     + torch.einsum("nkf,kf->nk", h, a[:, size:])[j], 0.2)
    dense = torch.full((10, 10, heads), -torch.inf, dtype=torch.float64).index_put((i, j), e)
    dense[i[~keep], j[~keep]] = -9e15
    expected = torch.einsum("ijk,jkf->ikf", torch.softmax(dense, dim=1), h)
    torch.testing.assert_close(fast.double(), expected, rtol=1e-4, atol=1e-4)


# ------------------------------------------------------------------ scene isolation


def test_scenes_are_isolated_at_inference() -> None:
    """Changing one scene's histories leaves every other scene's predictions unchanged, while
    agents of the changed scene do feel each other through the graph."""
    torch.manual_seed(0)
    m = AVRNNPredictor().eval()
    batch, hist = setup(num_scenes=4, agents=3, dtype=torch.float32)
    scene = batch.inference()
    p = m.predict(scene, hist, k=20, seed=2)

    moved = hist.clone()
    moved[3:6] += torch.tensor([0.4, -0.3])  # scene 1: rows 3, 4, 5
    moved[3:6, -1] += 0.25
    q = m.predict(scene, moved, k=20, seed=2)
    outside = torch.ones(hist.shape[0], dtype=torch.bool)
    outside[3:6] = False
    torch.testing.assert_close(q[outside], p[outside], rtol=0, atol=1e-5)
    assert (q[3:6] - p[3:6]).abs().max() > 1e-2

    # moving detection 5 changes the predictions of its scene-mate, the ego (row 3), even
    # though its history is the same: attention within the scene (VRNN would not)
    only = hist.clone()
    only[5, -3:] += 0.5
    r = m.predict(scene, only, k=20, seed=2)
    assert (r[3] - p[3]).abs().max() > 1e-4
    torch.testing.assert_close(r[outside], p[outside], rtol=0, atol=1e-5)


def test_far_agents_are_outside_the_adjacency() -> None:
    """exp(-d / 1.2) underflows to 0 in float32 beyond ~125 m: such pairs do not attend."""
    torch.manual_seed(0)
    m = AVRNNPredictor().eval()
    batch, hist = setup(num_scenes=1, agents=2, dtype=torch.float32)
    scene = batch.inference()
    base = m.predict(scene, hist, k=4, seed=0)
    far = hist.clone()
    far[1] += 500.0
    farther = hist.clone()
    farther[1] += 900.0
    p_far = m.predict(scene, far, k=4, seed=0)[0]
    p_farther = m.predict(scene, farther, k=4, seed=0)[0]
    torch.testing.assert_close(p_far, p_farther, rtol=0, atol=1e-6)
    assert (p_far - base[0]).abs().max() > 1e-4  # near, the same agent did attend


def test_wrong_scene_offsets_are_refused() -> None:
    m = AVRNNPredictor().eval()
    batch, hist = setup(num_scenes=2, agents=3, dtype=torch.float32)
    with pytest.raises(ValueError, match="scene_start"):
        m.predict(batch.inference(), hist[:4], k=2)


def test_shares_the_vrnn_core() -> None:
    assert issubclass(AVRNNPredictor, VRNNPredictor)
    assert AVRNNPredictor.training_spec == VRNNPredictor.training_spec
    assert (VRNNPredictor.sample_batches, AVRNNPredictor.sample_batches) == (1, 4)
