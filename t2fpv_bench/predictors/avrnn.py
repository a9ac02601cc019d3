"""A-VRNN predictor: the VRNN plus graph attention over the agents of a scene, as the T2FPV
reference runs it (docs/reference.md, "VRNN and A-VRNN"; the dense ``gat`` graph type).

After every step (history and rollout alike) the top GRU layer's state ``h`` [N, 96] is refined
over the scene graph::

    g = tanh(BatchNorm1d(att_out(elu(cat_k att_k(h)))))      # 4 heads 96 -> 8, then 32 -> 96
    h <- Linear(192, 96)([h, g])

Each attention layer (GAT, Velickovic et al.) projects ``W h`` (no bias) and scores every pair of
agents of a scene ``e_ij = LeakyReLU_0.2(a_1 . W h_i + a_2 . W h_j)``; the weights are the softmax
of ``e_ij`` over the neighbours ``j`` of ``i`` and the output ``sum_j alpha_ij W h_j`` (ELU on the
heads, which are concatenated; the output layer is a single head without ELU).  The neighbours of
``i`` are the agents ``j`` of its scene (itself included) whose adjacency ``exp(-|p_i - p_j| /
1.2)`` is positive (in float32 that is every pair closer than about 124 m; the value itself only
masks).  Positions ``p``: the history point of the step in the history pass, the predicted point
of the step in the rollout; each sample's copy of a scene is its own graph.

The BatchNorm normalises over all agents of the batch in training (so only there do scenes mix)
and uses its running statistics at inference.

A-VRNN draws its K samples in 4 batches (5 each for K = 20), all from the one history pass; the
batches are near-equal when K is not a multiple of 4 (the reference would drop the remainder).
Their noise is drawn batch after batch as the reference draws it.
The quirk options (``train_on_future``, ``noise``) are the VRNN's; with ``train_on_future`` the
future steps' graphs use the GT future positions.

Attention runs on the edge list of the scene blocks (every ordered pair within a scene), so
memory grows with the sum over scenes of (agents squared) x samples, never with (all agents)
squared, and nothing loops over scenes or agents.  Rows are gathered with ``index_select``, the
softmax maximum of each row is a segment maximum over its consecutive edges, the history pass
computes every step's adjacency at once, and the 4 sample batches roll out together, in blocks
of whole samples (:attr:`~t2fpv_bench.predictors.vrnn.VRNNPredictor.rollout_rows`), each
sample's graph being its own; the same values as the plain code.

Trainable parameters: 258,660 (the VRNN's 233,540 + graph block 6,592 + ``Linear(192, 96)``
18,528); the reference counts 259,244 with the VRNN's 584 unused LayerNorm parameters.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from t2fpv_bench.api import TrainingSpec
from t2fpv_bench.nn import tracks_grad
from t2fpv_bench.predictors.vrnn import HIDDEN, VRNNPredictor, _split

#: Scale (m) of the adjacency ``exp(-distance / SIGMA)``.
SIGMA = 1.2
HEADS = 4
HEAD_SIZE = 8
SLOPE = 0.2
#: Score of a pair outside the adjacency (the reference's masking value).
_MASKED = -9e15


def scene_edges(scene_start: Any, device: torch.device | None = None) -> tuple[Tensor, Tensor]:
    """Every ordered pair ``(i, j)`` of rows of the same scene, ``i == j`` included.

    ``scene_start`` [S + 1] row offsets; returns two int64 tensors [E] (E = sum of squared scene
    sizes), sorted by ``i``.
    """
    start = torch.as_tensor(scene_start, dtype=torch.int64, device=device).reshape(-1)
    sizes = torch.diff(start)
    scene = torch.repeat_interleave(torch.arange(len(sizes), device=start.device), sizes)
    row_n = sizes[scene]  # [A] size of each row's scene
    i = torch.repeat_interleave(torch.arange(len(scene), device=start.device), row_n)
    first = torch.cumsum(row_n, 0) - row_n  # first edge of each row
    j = start[scene][i] + torch.arange(len(i), device=start.device) - first[i]
    return i, j


class GraphAttention(nn.Module):
    """Graph attention layer with ``heads`` heads ``in_size -> out_size`` on an edge list.

    ``forward(x [N, in], edges (i, j[, counts]) [E], keep [E] bool)`` returns [N, heads, out]:
    ``sum_j alpha_ij W_k x_j`` with ``alpha`` the softmax over the kept edges of each ``i``
    (``counts`` [N]: the edges of each ``i``, which are consecutive).

    Rows are gathered with ``index_select`` (several times faster on CPU than advanced
    indexing, the same values) and, without autograd, the messages are weighted in place.
    """

    def __init__(self, in_size: int, out_size: int, heads: int = 1, slope: float = SLOPE):
        super().__init__()
        self.heads, self.out_size, self.slope = heads, out_size, slope
        self.weight = nn.Parameter(torch.empty(heads, in_size, out_size))
        self.attn = nn.Parameter(torch.empty(heads, 2 * out_size))
        with torch.no_grad():  # Xavier-uniform, gain 1.414, per head (as the reference)
            for k in range(heads):
                nn.init.xavier_uniform_(self.weight[k], gain=1.414)
                nn.init.xavier_uniform_(self.attn[k].view(-1, 1), gain=1.414)

    def forward(self, x: Tensor, edges: tuple[Tensor, ...], keep: Tensor) -> Tensor:
        i, j, counts = _with_counts(edges, x.shape[0])
        n, heads, f = x.shape[0], self.heads, self.out_size
        h = (x @ self.weight.transpose(0, 1).reshape(x.shape[1], heads * f)).view(n, heads, f)
        src = (h * self.attn[:, :f]).sum(-1)  # [N, H]
        dst = (h * self.attn[:, f:]).sum(-1)
        e = F.leaky_relu(src.index_select(0, i) + dst.index_select(0, j), self.slope)  # [E, H]
        e = torch.where(keep[:, None], e, e.new_tensor(_MASKED))
        # the largest score of each i (its edges are consecutive): exact, whatever the order
        top = torch.segment_reduce(e.detach(), "max", lengths=counts, axis=0, unsafe=True)
        w = torch.exp(e - top.index_select(0, i))
        alpha = w / w.new_zeros(n, heads).index_add(0, i, w).index_select(0, i)
        msg = h.index_select(0, j)  # [E, H, F]
        if tracks_grad(msg, alpha):
            return h.new_zeros(n, heads, f).index_add(0, i, alpha[..., None] * msg)
        return h.new_zeros(n, heads, f).index_add_(0, i, msg.mul_(alpha[..., None]))


class SceneGAT(nn.Module):
    """The reference's dense GAT block: heads 96 -> 8 (x4, ELU, concatenated), output attention
    32 -> 96, BatchNorm1d(96), tanh.  ``forward(h [N, 96], pos [N, 2], edges)`` -> [N, 96]."""

    def __init__(self, size: int = HIDDEN, heads: int = HEADS, head_size: int = HEAD_SIZE,
                 sigma: float = SIGMA) -> None:
        super().__init__()
        self.sigma = sigma
        self.attentions = GraphAttention(size, head_size, heads)
        self.out_att = GraphAttention(heads * head_size, size, 1)
        self.bn = nn.BatchNorm1d(size)

    def forward(self, h: Tensor, pos: Tensor, edges: tuple[Tensor, ...]) -> Tensor:
        edges = _with_counts(edges, h.shape[0])
        return self.attend(h, edges, self.adjacent(pos, edges))

    def adjacent(self, pos: Tensor, edges: tuple[Tensor, ...]) -> Tensor:
        """Which edges are in the adjacency: ``exp(-|p_i - p_j| / sigma) > 0`` [E] for
        positions [N, 2], or [E, T] for positions [N, T, 2] (every step at once)."""
        i, j = edges[:2]
        gap = pos.index_select(0, i) - pos.index_select(0, j)
        return torch.exp(-torch.linalg.vector_norm(gap, dim=-1) / self.sigma) > 0

    def attend(self, h: Tensor, edges: tuple[Tensor, Tensor, Tensor], keep: Tensor) -> Tensor:
        """The block on states ``h`` [N, 96] over the kept edges."""
        x = self.attentions(h, edges, keep)
        x = (F.elu(x) if tracks_grad(x) else F.elu_(x)).flatten(1)
        x = self.out_att(x, edges, keep).squeeze(1)
        return torch.tanh(self.bn(x))


def _with_counts(edges: tuple[Tensor, ...], num_rows: int) -> tuple[Tensor, Tensor, Tensor]:
    """``(i, j, counts)``: the edges with the number of edges of each row (counted when not
    given)."""
    if len(edges) == 3:
        return edges  # type: ignore[return-value]
    i, j = edges
    return i, j, torch.bincount(i, minlength=num_rows)


class AVRNNPredictor(VRNNPredictor):
    """A-VRNN trajectory predictor (T2FPV reference configuration); options as VRNN's."""

    name: ClassVar[str] = "avrnn"
    version: ClassVar[str] = "1.0"
    api_version: ClassVar[int] = 1
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(lr=1e-5)
    sample_batches: ClassVar[int] = 4

    def __init__(self, train_on_future: bool = False, noise: str = "uniform") -> None:
        super().__init__(train_on_future=train_on_future, noise=noise)
        self.graph = SceneGAT()
        self.lg = nn.Linear(2 * HIDDEN, HIDDEN)

    def _graph(self, scene_start: Any, num_agents: int, device: torch.device) -> Any:
        start = torch.as_tensor(scene_start, dtype=torch.int64).reshape(-1)
        if len(start) == 0 or int(start[0]) != 0 or int(start[-1]) != num_agents:
            raise ValueError(f"A-VRNN: scene_start {start.tolist()[:4]}... does not cover the "
                             f"history's {num_agents} rows; expected the batch's own offsets")
        i, j = scene_edges(start, device)
        return i, j, torch.bincount(i, minlength=num_agents)

    def _replicate(self, graph: Any, copies: int, num_agents: int) -> Any:
        i, j, counts = _with_counts(graph, num_agents)
        shift = (torch.arange(copies, device=i.device) * num_agents)[:, None]
        return (i[None] + shift).reshape(-1), (j[None] + shift).reshape(-1), counts.repeat(copies)

    def _row_chunks(self, graph: Any, copies: int, num_agents: int) -> list[tuple[int, int, Any]]:
        """Blocks of whole samples (a sample's copy of a scene is one graph), about
        :attr:`rollout_rows` rows each, with their replicated edges."""
        per = max(1, self.rollout_rows // max(num_agents, 1))
        edges: dict[int, Any] = {}
        blocks, first = [], 0
        for count in _split(copies, -(-copies // per)):
            if count not in edges:
                edges[count] = self._replicate(graph, count, num_agents)
            blocks.append((first * num_agents, (first + count) * num_agents, edges[count]))
            first += count
        return blocks

    def _step_graph(self, graph: Any, pos: Tensor) -> Any:
        edges = _with_counts(graph, pos.shape[0])
        return edges, self.graph.adjacent(pos, edges)

    def _step_graphs(self, graph: Any, pos: Tensor) -> list[Any]:
        edges = _with_counts(graph, pos.shape[0])
        keep = self.graph.adjacent(pos, edges)  # [E, T]: every step's adjacency at once
        return [(edges, k) for k in keep.unbind(1)]

    def _refine(self, h_top: Tensor, step_graph: Any) -> Tensor:
        edges, keep = step_graph
        g = self.graph.attend(h_top, edges, keep)
        lg = self.lg
        # lg([h, g]): h's part (with the bias), g's part accumulated onto it by the product
        out = F.linear(h_top, lg.weight[:, :HIDDEN], lg.bias)
        w_g = lg.weight[:, HIDDEN:].t()
        return torch.addmm(out, g, w_g) if tracks_grad(out, g) else out.addmm_(g, w_g)
