"""VRNN predictor (variational recurrent network, after the AC-VRNN authors' code), as the T2FPV
reference runs it (docs/reference.md, "VRNN and A-VRNN").

Architecture (hidden 96, latent 24; MLP blocks ``Linear + LayerNorm + leaky ReLU``, the last layer
linear):

* ``f_x``: displacement features 2 -> 96 -> 96;
* ``enc`` (posterior): ``[f_x(d_t), h_top]`` 192 -> [96, 64] -> 48, mean and log variance of z;
* ``prior``: ``h_top`` 96 -> [96, 64] -> 48;
* ``f_z``: latent features 24 -> 96 -> 96;
* ``dec``: ``[f_z(z_t), h_top]`` 192 -> [96, 64] -> 4, mean and log variance of the displacement;
* ``rnn``: ``GRU(192, 96, 2 layers)`` fed with ``[f_x(d_t), f_z(z_t)]``; ``h_top`` is the state
  of its top layer.

Input: the displacements of the complete (imputed/corrected) history, world metres per step, no
normalisation: ``d_0 = 0``, ``d_t = x_t - x_{t-1}`` (the first displacement is zero, not
``x_0 - x_{-1}``, so step 0 always fits a zero displacement).

Training (the reference trainer): the network runs over the 8 history displacements with z from
the posterior; the loss is ``KL(q || p) + NLL``, each the sum over the 8 steps of the mean over all
agents of the batch (ego included) of ``0.5 * sum_d(...)``:
``KL = 0.5 (sum(lv_p - lv_q) - 24 + sum(exp(lv_q - lv_p)) + sum((mu_q - mu_p)^2 / exp(lv_p)))``
and ``NLL = 0.5 (sum((d - mu)^2 / exp(lv)) + 2 log(2 pi) + sum(lv))`` (the full Gaussian
negative log-likelihood of the displacement).  The KL weight is 1 (the reference's warm-up is
off).

Inference: the same history pass (posterior z, one noise draw per agent) gives the state, which
is shared by all K samples; each sample then rolls 12 steps from the prior, feeding the decoder
*mean* back through ``f_x`` (the decoder variance is not sampled).  The positions are the last
history point plus the cumulative displacements.  VRNN draws its K samples in one batch.

Noise at inference: the rollout noise comes from a ``torch.Generator`` seeded with ``seed``.
The history pass's draw, being shared by all K samples, cannot average out over them, so it is
keyed by the agent instead of its row: a counter-based hash (splitmix64) of ``seed`` and the bits
of the agent's own history gives its [8, 24] noise (:func:`keyed_noise`), uniform or Gaussian as
configured.  Each agent's draw is thus the same wherever its scene sits in a batch, and the
agents' draws are as independent as in the reference (agents with bit-identical histories share
one).  Training draws all noise from torch's global RNG.

Reference quirks, reproduced by default, each with a named fix:

* ``train_on_future=False``: the future is never used in training (only the 8 observed
  displacements, so the network never learns to roll out beyond the history);
  ``train_on_future=True`` runs the network over the 20-step sequence history + GT future,
  teacher-forced (posterior z from the true displacement at every step), the first future
  displacement being ``gt_fut[0] - history[-1]`` (the one that, added to the anchor used at
  test, reaches the ground truth); KL and NLL then sum over 20 steps.
* ``noise="uniform"``: the reparameterisation ``z = mu + eps * exp(lv / 2)`` draws ``eps`` from
  uniform [0, 1) instead of N(0, 1) (training and inference alike); ``noise="gaussian"`` draws
  N(0, 1).

Trainable parameters: 233,540.  The reference counts 234,124: each of its five MLPs also holds a
``LayerNorm`` of its output size that is never applied (584 parameters that never train); they are
left out, as in CoFE.

Speed: the parts of the step inputs that do not depend on the recurrent state (``f_x`` of the
given displacements and its projections into the posterior and the GRU) are computed for all
steps at once; concatenated inputs are split into per-part projections, and products of one
state are one product (``h_top`` into the posterior and ``W_hh_l1``, ``h_bottom`` into
``W_ih_l1`` and the next step's ``W_hh_l0``).  The prior and the decoder of the history pass do
not feed the recurrence: training runs them on all steps at once after it, inference not at all
(their KL and NLL are training's).  The rollout (no autograd) steps its rows in blocks of about
:attr:`VRNNPredictor.rollout_rows` (cache-sized, few fresh allocations), accumulates each sum
of a product and a tensor in the product's output (``addmm``) and runs activations and gate
arithmetic in place.  All of it is the same arithmetic in the same order: the samples are
bit-identical to the plain step-by-step code on the CPU (the gradients are equal to float
precision, their sums being grouped differently).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from t2fpv_bench.api import Predictor, TrainingSpec
from t2fpv_bench.batch import PRED_LEN, SceneBatch, TrainingBatch
from t2fpv_bench.nn import MLP, gru_gates, run_layers

NOISES = ("uniform", "gaussian")
HIDDEN = 96
LATENT = 24
DIM = 2
_LOG_2PI = math.log(2.0 * math.pi)


def displacements(seq: Tensor) -> Tensor:
    """Displacements [A, T, 2] of positions [A, T, 2]: ``d_0 = 0``, ``d_t = x_t - x_{t-1}``."""
    return torch.diff(seq, dim=1, prepend=seq[:, :1])


def draw_noise(shape: tuple[int, ...], noise: str, generator: torch.Generator | None = None,
               like: Tensor | None = None) -> Tensor:
    """Reparameterisation noise of ``shape``: uniform [0, 1) or N(0, 1).

    With a ``generator`` the draw is made on the CPU (so a seed gives the same numbers on every
    device) and moved to ``like``'s device and dtype; without one, torch's global RNG draws it
    on ``like``'s device.
    """
    if noise not in NOISES:
        raise ValueError(f"noise must be one of {NOISES}, got {noise!r}")
    fn = torch.rand if noise == "uniform" else torch.randn
    if generator is not None:
        eps = fn(shape, generator=generator, dtype=torch.float32)
        return eps if like is None else eps.to(device=like.device, dtype=like.dtype)
    if like is None:
        return fn(shape)
    return fn(shape, device=like.device, dtype=like.dtype)


_GOLDEN = 0x9E3779B97F4A7C15


def _splitmix(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of uint64 ``x`` (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def keyed_noise(hist: Tensor, seed: int, count: int, noise: str) -> Tensor:
    """Noise [A, count] keyed by each agent's history [A, T, 2] (its float32 bits) and ``seed``.

    Row ``r`` depends on ``hist[r]`` and ``seed`` only: uniform [0, 1) (53-bit) or N(0, 1) (the
    inverse normal CDF of a uniform in (0, 1)), from a splitmix64 stream per agent.  Returned in
    ``hist``'s dtype and device.
    """
    if noise not in NOISES:
        raise ValueError(f"noise must be one of {NOISES}, got {noise!r}")
    a = hist.shape[0]
    words = hist.detach().to("cpu", torch.float32).numpy().reshape(a, -1).view(np.uint32)
    golden = np.array([_GOLDEN], dtype=np.uint64)
    key = np.repeat(_splitmix(np.array([int(seed) % 2**64], dtype=np.uint64) + golden), a)
    for word in words.T.astype(np.uint64):
        key = _splitmix((key ^ word) + golden)
    counter = np.arange(1, count + 1, dtype=np.uint64) * golden
    bits = (_splitmix(key[:, None] + counter[None, :]) >> np.uint64(11)).astype(np.float64)
    if noise == "uniform":
        out = torch.from_numpy(bits * 2.0**-53)
    else:
        out = torch.special.ndtri(torch.from_numpy((bits + 0.5) * 2.0**-53))
    return out.to(device=hist.device, dtype=hist.dtype)


def gaussian_kld(mu_q: Tensor, lv_q: Tensor, mu_p: Tensor, lv_p: Tensor) -> Tensor:
    """``KL(N(mu_q, e^lv_q) || N(mu_p, e^lv_p))`` summed over the last axis."""
    return 0.5 * ((lv_p - lv_q) - 1.0 + torch.exp(lv_q - lv_p)
                  + (mu_q - mu_p).pow(2) / torch.exp(lv_p)).sum(-1)


def gaussian_nll(mu: Tensor, lv: Tensor, x: Tensor) -> Tensor:
    """Gaussian negative log-likelihood of ``x`` summed over the last axis."""
    return 0.5 * ((x - mu).pow(2) / torch.exp(lv) + lv + _LOG_2PI).sum(-1)


class VRNNPredictor(nn.Module, Predictor):
    """VRNN trajectory predictor (T2FPV reference configuration).

    ``train_on_future`` (default False, the reference) also trains on the GT future
    displacements, teacher-forced; ``noise`` is ``"uniform"`` (the reference) or ``"gaussian"``
    reparameterisation noise.
    """

    name: ClassVar[str] = "vrnn"
    version: ClassVar[str] = "1.0"
    api_version: ClassVar[int] = 1
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(lr=1e-5)
    #: Batches the K samples are drawn in (the reference: one for VRNN).
    sample_batches: ClassVar[int] = 1
    #: Rows the rollout steps at a time (a block's states and gates stay in cache).
    rollout_rows: ClassVar[int] = 1024

    def __init__(self, train_on_future: bool = False, noise: str = "uniform") -> None:
        super().__init__()
        if noise not in NOISES:
            raise ValueError(f"noise must be one of {NOISES}, got {noise!r}")
        self.train_on_future = bool(train_on_future)
        self.noise = noise
        hid, lat = HIDDEN, LATENT
        self.f_x = MLP([DIM, hid, hid])
        self.enc = MLP([2 * hid, 96, 64, 2 * lat])
        self.prior = MLP([hid, 96, 64, 2 * lat])
        self.f_z = MLP([lat, hid, hid])
        self.dec = MLP([2 * hid, 96, 64, 2 * DIM])
        self.rnn = nn.GRU(2 * hid, hid, num_layers=2)
        #: Float values of the last training loss's terms (kld, nll).
        self.last_loss_terms: dict[str, float] = {}

    # ------------------------------------------------------------------ plugin API

    def loss(self, batch: TrainingBatch, history: Any) -> Tensor:
        """Training loss ``KL + NLL`` of a batch (history only, or history + GT future)."""
        seq = self._tensor(history)
        if self.train_on_future:
            seq = torch.cat([seq, self._tensor(batch.gt_fut)], dim=1)
        graph = self._graph(batch.scene_start, seq.shape[0], seq.device)
        eps = draw_noise((seq.shape[1], seq.shape[0], LATENT), self.noise, like=seq)
        kld, nll, _ = self.observe(displacements(seq), seq, eps, graph)
        self.last_loss_terms = {"kld": kld.item(), "nll": nll.item()}
        return kld + nll

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Tensor:
        """K futures [A, k, 12, 2] (world metres) rolled from the prior, seeded by ``seed``."""
        with torch.inference_mode():
            hist = self._tensor(history)
            a, steps = hist.shape[0], hist.shape[1]
            if a == 0:
                return hist.new_zeros(0, int(k), PRED_LEN, 2)
            gen = torch.Generator().manual_seed(int(seed))
            graph = self._graph(batch.scene_start, a, hist.device)
            eps = keyed_noise(hist, seed, steps * LATENT, self.noise)
            eps = eps.view(a, steps, LATENT).transpose(0, 1)
            h = self._history(displacements(hist), hist, eps, graph)[:2]
            # each sample batch's noise drawn in turn, as the reference draws it; the batches
            # then roll out together (their rows never meet)
            eps = [draw_noise((PRED_LEN, kb, a, LATENT), self.noise, gen, like=hist)
                   for kb in _split(int(k), self.sample_batches)]
            eps = eps[0] if len(eps) == 1 else torch.cat(eps, dim=1)
            return self.rollout(h, hist[:, -1], eps, graph).permute(1, 0, 2, 3)

    # ------------------------------------------------------------------ the network

    def observe(
        self, disp: Tensor, pos: Tensor, eps: Tensor, graph: Any = None
    ) -> tuple[Tensor, Tensor, tuple[Tensor, Tensor]]:
        """Run over given displacements with z from the posterior.

        ``disp`` [A, T, 2] displacements, ``pos`` [A, T, 2] the positions they lead to (used by
        interaction models), ``eps`` [T, A, 24] reparameterisation noise, ``graph`` what
        :meth:`_graph` returned.  Returns ``(KL, NLL, (h_bottom, h_top))``: the losses summed
        over the T steps of their mean over agents, and the GRU states [A, 96] after the last
        step.
        """
        a = disp.shape[0]
        h0, h1, post, tops, fzs = self._history(disp, pos, eps, graph, keep=True)
        # the prior and the decoder do not feed the recurrence: all steps at once
        top, fz = torch.stack(tops), torch.stack(fzs)  # [T, A, 96]
        mu_q, lv_q = torch.stack(post).chunk(2, dim=-1)  # [T, A, 24]
        mu_p, lv_p = self.prior(top).chunk(2, dim=-1)
        mu_x, lv_x = self._decode(fz, top).chunk(2, dim=-1)  # [T, A, 2]
        kld = gaussian_kld(mu_q, lv_q, mu_p, lv_p).sum() / a
        nll = gaussian_nll(mu_x, lv_x, disp.transpose(0, 1)).sum() / a
        return kld, nll, (h0, h1)

    def _history(self, disp: Tensor, pos: Tensor, eps: Tensor, graph: Any,
                 keep: bool = False) -> tuple[Any, ...]:
        """The recurrence of :meth:`observe`: ``(h_bottom, h_top)`` after the last step and,
        with ``keep``, per step the posterior outputs [A, 48], the top state the step starts
        from and ``f_z(z)`` [A, 96] (what the prior and the decoder read)."""
        a = disp.shape[0]
        hid = HIDDEN
        rnn = self.rnn
        fx = self.f_x(disp)  # [A, T, 96]
        enc_x = self.enc.first_partial(fx, 0, hid, bias=True)  # [A, T, 96]
        gi_x = F.linear(fx, rnn.weight_ih_l0[:, :hid], rnn.bias_ih_l0)  # [A, T, 288]
        w_ih_z = rnn.weight_ih_l0[:, hid:].t()
        # the products sharing an input in one: h_top -> [encoder part, W_hh_l1] (the encoder
        # part without bias), h_bottom -> [W_ih_l1, the next step's W_hh_l0]
        w_top = torch.cat([self.enc.first.weight[:, hid:], rnn.weight_hh_l1])
        b_top = torch.cat([rnn.bias_hh_l1.new_zeros(hid), rnn.bias_hh_l1])
        w_bottom = torch.cat([rnn.weight_ih_l1, rnn.weight_hh_l0])
        b_bottom = torch.cat([rnn.bias_ih_l1, rnn.bias_hh_l0])
        h0 = disp.new_zeros(a, hid)
        h1 = disp.new_zeros(a, hid)
        gh0 = F.linear(h0, rnn.weight_hh_l0, rnn.bias_hh_l0)
        step_graphs = self._step_graphs(graph, pos)
        post, tops, fzs = [], [], []
        # unbound once: a slice per step would back-propagate through a full-size zero tensor
        # per step
        steps_in = zip(enc_x.unbind(1), gi_x.unbind(1), eps.unbind(0), step_graphs, strict=True)
        last = enc_x.shape[1] - 1
        for t, (enc_t, gi_t, eps_t, graph_t) in enumerate(steps_in):
            enc_h, gh1 = F.linear(h1, w_top, b_top).split([hid, 3 * hid], dim=1)
            q = self.enc.after_first(enc_t + enc_h)
            mu_q, lv_q = q.chunk(2, dim=-1)
            fz = self.f_z(mu_q + eps_t * torch.exp(0.5 * lv_q))
            if keep:
                post.append(q)
                tops.append(h1)
                fzs.append(fz)
            h0 = gru_gates(torch.addmm(gi_t, fz, w_ih_z), h0, None, None, gh=gh0)
            if t < last:
                gi1, gh0 = F.linear(h0, w_bottom, b_bottom).split([3 * hid, 3 * hid], dim=1)
            else:
                gi1 = F.linear(h0, rnn.weight_ih_l1, rnn.bias_ih_l1)
            h1 = self._refine(gru_gates(gi1, h1, None, None, gh=gh1), graph_t)
        return (h0, h1, post, tops, fzs) if keep else (h0, h1)

    def rollout(self, h: tuple[Tensor, Tensor], last: Tensor, eps: Tensor,
                graph: Any = None) -> Tensor:
        """Roll ``eps.shape[1]`` samples 12 steps from the prior (no autograd).

        ``h`` the states [A, 96] after the history, ``last`` [A, 2] the last history point,
        ``eps`` [12, kb, A, 24] noise.  Returns positions [kb, A, 12, 2]: ``last`` plus the
        cumulative decoder means.  Rows are sample-major (sample s, agent i at ``s * A + i``),
        as in the reference; they are stepped in blocks of about :attr:`rollout_rows` (whole
        samples where there is a graph), which gives the same values as all rows at once.
        """
        steps, kb, a = eps.shape[:3]
        out = last.new_empty(kb * a, steps, DIM)
        eps = eps.reshape(steps, kb * a, LATENT)
        with torch.no_grad():
            for start, stop, chunk_graph in self._row_chunks(graph, kb, a):
                agent = torch.arange(start, stop, device=last.device) % a
                self._roll(*(x.index_select(0, agent) for x in (h[0], h[1], last)),
                           eps[:, start:stop], chunk_graph, out[start:stop])
        return out.view(kb, a, steps, DIM)

    def _roll(self, h0: Tensor, h1: Tensor, pos: Tensor, eps: Tensor, graph: Any,
              out: Tensor) -> None:
        """The rollout of one block of rows: ``eps`` [12, N, 24], positions into ``out``
        [N, 12, 2].  Each sum of a product and a tensor is accumulated in the product's output
        (``addmm``), the activations and gates run in place: the arithmetic of the
        reference's step, fewer passes over memory."""
        hid = HIDDEN
        rnn, dec = self.rnn, self.dec
        w_dec_z, b_dec = dec.first.weight[:, :hid].t(), dec.first.bias
        w_dec_h = dec.first.weight[:, hid:].t()
        dec_hidden = list(dec)[1:-1]
        w_mean, b_mean = dec[-1].weight[:DIM], dec[-1].bias[:DIM]
        w_ih_x, b_ih = rnn.weight_ih_l0[:, :hid], rnn.bias_ih_l0
        w_ih_z = rnn.weight_ih_l0[:, hid:].t()
        steps = eps.shape[0]
        for t in range(steps):
            mu_p, lv_p = self.prior(h1).chunk(2, dim=-1)
            fz = self.f_z(lv_p.mul(0.5).exp_().mul_(eps[t]).add_(mu_p))  # mu + eps e^(lv / 2)
            x = torch.addmm(b_dec, fz, w_dec_z).addmm_(h1, w_dec_h)  # dec.first([fz, h1])
            x = run_layers(dec_hidden, x, w_mean)  # its hidden layers
            mean = F.linear(x, w_mean, b_mean)
            pos = torch.add(pos, mean, out=out[:, t])
            if t + 1 < steps:  # the state after the last step is never used
                gi0 = F.linear(self.f_x(mean), w_ih_x, b_ih).addmm_(fz, w_ih_z)
                h0, h1 = self._recur(gi0, h0, h1)
                h1 = self._refine(h1, self._step_graph(graph, pos))

    def _decode(self, fz: Tensor, h_top: Tensor) -> Tensor:
        """``dec([fz, h_top])`` [..., 4]."""
        dec = self.dec
        pre = dec.first_partial(fz, 0, HIDDEN, bias=True)
        return dec.after_first(pre + dec.first_partial(h_top, HIDDEN, 2 * HIDDEN, bias=False))

    def _recur(self, gi0: Tensor, h0: Tensor, h1: Tensor) -> tuple[Tensor, Tensor]:
        """One step of the 2-layer GRU, ``gi0`` being its bottom layer's input gates (with the
        bias)."""
        rnn = self.rnn
        h0 = gru_gates(gi0, h0, rnn.weight_hh_l0, rnn.bias_hh_l0)
        gi1 = F.linear(h0, rnn.weight_ih_l1, rnn.bias_ih_l1)
        return h0, gru_gates(gi1, h1, rnn.weight_hh_l1, rnn.bias_hh_l1)

    # ------------------------------------------------------------------ interaction hooks

    def _graph(self, scene_start: Any, num_agents: int, device: torch.device) -> Any:
        """Interaction structure of a batch; VRNN has none."""
        return None

    def _replicate(self, graph: Any, copies: int, num_agents: int) -> Any:
        """The structure of ``copies`` sample-major copies of the batch."""
        return graph

    def _row_chunks(self, graph: Any, copies: int, num_agents: int) -> list[tuple[int, int, Any]]:
        """Blocks ``(start, stop, structure)`` of the ``copies * num_agents`` rollout rows;
        VRNN's rows are independent, so any near-equal blocks of about :attr:`rollout_rows`."""
        n = copies * num_agents
        bounds = np.cumsum([0] + _split(n, max(1, round(n / self.rollout_rows))))
        return [(int(s), int(e), graph) for s, e in zip(bounds[:-1], bounds[1:], strict=True)]

    def _step_graph(self, graph: Any, pos: Tensor) -> Any:
        """What :meth:`_refine` needs for a step at positions ``pos`` [N, 2]; VRNN: nothing."""
        return None

    def _step_graphs(self, graph: Any, pos: Tensor) -> list[Any]:
        """:meth:`_step_graph` of every step of positions [A, T, 2]."""
        return [None] * pos.shape[1]

    def _refine(self, h_top: Tensor, step_graph: Any) -> Tensor:
        """The top GRU state after a step (``step_graph`` from :meth:`_step_graph`); VRNN leaves
        it unchanged."""
        return h_top

    def _tensor(self, x: Any) -> Tensor:
        p = self.f_x.first.weight
        return torch.as_tensor(x, dtype=p.dtype, device=p.device)


def _split(k: int, batches: int) -> list[int]:
    """Sizes of ``batches`` (at most) near-equal, non-empty batches of ``k`` samples."""
    base, extra = divmod(k, batches)
    return [base + (i < extra) for i in range(batches) if base + (i < extra) > 0]
