"""SGNet-CVAE predictor (Wang et al. 2022, with BiTraP's CVAE), as the T2FPV reference runs it.

Architecture (hidden 96, goal size 24, latent 32, 8 encoder steps, 12 decoder steps):

* input per step: velocity and acceleration of the complete history, world metres per step,
  no normalisation (``v_0 = a_0 = 0``, ``v_t = x_t - x_{t-1}``, ``a_t = v_t - v_{t-1}``);
* embedding ``Linear(4, 96)`` [+ LayerNorm] + ReLU; encoder ``GRUCell(96 + 24, 96)`` fed with
  the attention-pooled goals of the previous step;
* stepwise goal estimator: ``GRUCell(24, 24)`` rolled 12 steps from the encoder state, goals
  regressed through ``Linear(24, 96)`` + the shared ``Linear(96, 2)`` regressor, attention over
  the 12 goals for the encoder and, per decoder step, over the goals not yet reached;
* CVAE: prior ``96 -> 128 -> 64 -> 64`` and posterior ``192 -> 128 -> 64 -> 64`` (mean and log
  variance of a 32-d latent); the posterior sees a bidirectional ``GRU(2, 48)`` summary of the
  future offsets, whose forward direction starts from ``Linear(4, 48)`` of the current input
  (BiTraP); noise N(0, 1); ``KL(q || p)`` per encoder step, batch-mean, clamped below at 1e-3;
* decoder ``GRUCell(24 + 96, 96)`` from ``Linear(96 + 32, 96)`` of (state, latent), then the
  shared ``Linear(96, 2)``: offsets from the position at the encoder step.

Training predicts 12 steps from each of the 8 encoder steps (targets from the history followed
by the GT future, offsets from the position at that step).  Loss (the reference trainer's):
``goal + dec + KL`` where ``goal`` is the per-agent displacement error of the goals (sum over the
12 steps, mean over the encoder steps) summed over agents / 12, and ``dec`` the same for the best
of K decoder samples (one sample index per agent, chosen on the mean over the encoder steps).
At test only the last encoder step is decoded, K samples from the prior, anchored on the last
history point.

``layer_norm=True`` (default) is the reference configuration (``layer_norm: true`` in its model
files): every hidden ``Linear`` is followed by ``LayerNorm``.  A reference quirk comes with it:
the goal attention scores are ``ReLU(LayerNorm(Linear(.)))`` over a size-1 axis, i.e. a
constant, so both goal attentions are uniform.  ``layer_norm=False`` is the plain SGNet/BiTraP
layout.  Trainable parameters: 246,616 with ``layer_norm=True``, 244,596 without.

Speed: the 8 encoder steps are folded into the batch for the CVAE and the decoder.  The best-of-K
loss only back-propagates through the best sample, so all K samples are decoded once without
autograd (in cache-sized chunks) to find it, and only that sample is decoded again with
autograd: the same loss value and gradient as decoding all K with autograd, at a fraction of the
cost.  At test the encoder computes the decoder heads (state, goal gates) of the last step only,
and all K samples share that one history encoding; the same values as the full encoding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from t2fpv_bench.api import Predictor
from t2fpv_bench.batch import OBS_LEN, PRED_LEN, SceneBatch, TrainingBatch
from t2fpv_bench.nn import MLP, gru_gates

TARGET_HISTORIES = ("input", "gt")
#: Rows (encoder-step groups x samples) per thread in a chunk of the autograd-free decoder.
_CHUNK_ROWS = 1024


@dataclass
class _Encoded:
    """Per-encoder-step quantities of a batch (A agents, T = 8 steps)."""

    feats: Tensor  # [A, T, 4] velocity, acceleration
    dec_hidden: Tensor  # [A, T, 96] enc_to_dec_hidden(encoder state)
    goal_traj: Tensor  # [A, T, 12, 2] goal offsets
    goal_gi: Tensor  # [A, T, 12, 288] goal part of the decoder GRU input gates (+ b_ih)


def motion_features(history: Tensor) -> Tensor:
    """Velocity and acceleration per step [A, 8, 4] of absolute positions [A, 8, 2]."""
    vel = torch.diff(history, dim=1, prepend=history[:, :1])
    acc = torch.diff(vel, dim=1, prepend=vel[:, :1])
    return torch.cat([vel, acc], dim=-1)


def stepwise_targets(past: Tensor, future: Tensor) -> Tensor:
    """Offsets [A, 8, 12, 2] of the next 12 positions from the position at each history step.

    The sequence is ``past`` [A, 8, 2] followed by ``future`` [A, 12, 2].
    """
    seq = torch.cat([past, future], dim=1)
    steps = torch.arange(OBS_LEN, device=seq.device)
    ahead = steps[:, None] + 1 + torch.arange(PRED_LEN, device=seq.device)[None, :]
    return seq[:, ahead] - past[:, :, None, :]


class SGNetPredictor(nn.Module, Predictor):
    """SGNet-CVAE trajectory predictor (T2FPV reference configuration).

    ``k_train`` is K of the best-of-K training loss (20).  ``target_history`` chooses the past
    part of the per-encoder-step training targets: ``"input"`` (default, the reference) uses the
    history the model is given (imputed/corrected), ``"gt"`` the ground-truth history.
    """

    name: ClassVar[str] = "sgnet"
    version: ClassVar[str] = "1.0"
    api_version: ClassVar[int] = 1

    def __init__(
        self, k_train: int = 20, layer_norm: bool = True, target_history: str = "input"
    ) -> None:
        super().__init__()
        if int(k_train) < 1:
            raise ValueError(f"k_train must be >= 1, got {k_train}")
        if target_history not in TARGET_HISTORIES:
            raise ValueError(
                f"target_history must be one of {TARGET_HISTORIES}, got {target_history!r}"
            )
        self.k_train = int(k_train)
        self.layer_norm = bool(layer_norm)
        self.target_history = target_history
        hid, goal, lat, inp = 96, 24, 32, 4
        self.hidden_size, self.goal_size, self.latent_dim = hid, goal, lat

        def block(a: int, b: int) -> MLP:
            return MLP([a, b], "relu", layer_norm=self.layer_norm, last_activation=True)

        def gauss(a: int) -> MLP:
            return MLP([a, 128, 64, 2 * lat], "relu", layer_norm=self.layer_norm)

        self.feature_extractor = block(inp, hid)
        self.regressor = nn.Linear(hid, 2)
        self.enc_goal_attn = block(goal, 1)
        self.dec_goal_attn = block(goal, 1)
        self.enc_to_goal_hidden = block(hid, goal)
        self.goal_hidden_to_traj = block(goal, hid)
        self.cvae_to_dec_hidden = block(hid + lat, hid)
        self.enc_to_dec_hidden = block(hid, hid)
        self.goal_hidden_to_input = block(goal, goal)
        self.dec_hidden_to_input = block(hid, hid)
        self.goal_to_enc = block(goal, goal)
        self.goal_to_dec = block(goal, goal)
        self.traj_enc_cell = nn.GRUCell(hid + goal, hid)
        self.goal_cell = nn.GRUCell(goal, goal)
        self.dec_cell = nn.GRUCell(goal + hid, hid)
        # BiTraP CVAE
        self.node_future_encoder_h = block(inp, hid // 2)
        self.gt_goal_encoder = nn.GRU(2, hid // 2, bidirectional=True, batch_first=True)
        self.p_z_x = gauss(hid)
        self.q_z_xy = gauss(2 * hid)
        #: Float values of the last training loss's terms (goal, dec, kld).
        self.last_loss_terms: dict[str, float] = {}

    # ------------------------------------------------------------------ plugin API

    def loss(self, batch: TrainingBatch, history: Any) -> Tensor:
        """Training loss ``goal + dec + KL`` of a batch, predicting from every encoder step."""
        hist = self._tensor(history)
        fut = self._tensor(batch.gt_fut)
        past = hist if self.target_history == "input" else self._tensor(batch.gt_hist)
        eps = torch.randn(
            hist.shape[0], OBS_LEN, self.k_train, self.latent_dim,
            device=hist.device, dtype=hist.dtype,
        )
        return self.loss_terms(hist, stepwise_targets(past, fut), eps)

    def predict(self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0) -> Tensor:
        """K futures [A, k, 12, 2] (world metres) from the prior, seeded by ``seed``."""
        del batch  # SGNet sees only the (imputed/corrected) history
        with torch.inference_mode():
            hist = self._tensor(history)
            a = hist.shape[0]
            gen = torch.Generator().manual_seed(int(seed))
            eps = torch.randn(a, int(k), self.latent_dim, generator=gen, dtype=torch.float32)
            eps = eps.to(device=hist.device, dtype=hist.dtype)
            if a == 0:
                return hist.new_zeros(0, int(k), PRED_LEN, 2)
            dec_hidden, goal_gi = self._encode_last(hist)
            mu, logvar = self.p_z_x(dec_hidden).chunk(2, dim=-1)
            z = mu[:, None] + eps * torch.exp(0.5 * logvar)[:, None]
            h0 = self._decoder_start(dec_hidden, z)
            offsets = self._decode_fast(h0, goal_gi)
            return hist[:, -1, None, None, :] + offsets

    # ------------------------------------------------------------------ training internals

    def loss_terms(self, hist: Tensor, targets: Tensor, eps: Tensor) -> Tensor:
        """Loss for history [A, 8, 2], step targets [A, 8, 12, 2] and latent noise [A, 8, K, 32]."""
        a, k = hist.shape[0], eps.shape[2]
        enc = self._encode(hist)
        goal = torch.linalg.vector_norm(enc.goal_traj - targets, dim=-1).sum(-1).mean(-1)
        goal_loss = goal.sum() / PRED_LEN

        mu_p, lv_p = self.p_z_x(enc.dec_hidden).chunk(2, dim=-1)
        mu_q, lv_q = self._posterior(enc, targets).chunk(2, dim=-1)
        kld = 0.5 * (lv_q.exp() / lv_p.exp() + (mu_p - mu_q).pow(2) / lv_p.exp() - 1
                     + (lv_p - lv_q))
        kld_loss = kld.sum(-1).mean(0).clamp(min=1e-3).sum()

        std_q = torch.exp(0.5 * lv_q)
        with torch.no_grad():  # decode all K samples to find each agent's best one
            z_all = mu_q[:, :, None] + eps * std_q[:, :, None]
            h0 = self._decoder_start(enc.dec_hidden.detach(), z_all.detach())
            off = self._decode_fast(
                h0.reshape(a * OBS_LEN, k, -1),
                enc.goal_gi.detach().reshape(a * OBS_LEN, PRED_LEN, -1),
            ).view(a, OBS_LEN, k, PRED_LEN, 2)
            err = torch.linalg.vector_norm(off - targets[:, :, None], dim=-1).sum(-1).mean(1)
            best = err.argmin(dim=1)
        rows = torch.arange(a, device=hist.device)
        z = mu_q + eps[rows, :, best] * std_q  # [A, 8, 32], with autograd
        h0 = self._decoder_start(enc.dec_hidden.reshape(a * OBS_LEN, -1),
                                 z.reshape(a * OBS_LEN, 1, -1))
        dec = self._decode(h0, enc.goal_gi.reshape(a * OBS_LEN, PRED_LEN, -1))
        dec = dec.view(a, OBS_LEN, PRED_LEN, 2)
        dec_loss = torch.linalg.vector_norm(dec - targets, dim=-1).sum(-1).mean(-1).sum()
        dec_loss = dec_loss / PRED_LEN
        self.last_loss_terms = {
            "goal": goal_loss.item(), "dec": dec_loss.item(), "kld": kld_loss.item()
        }
        return goal_loss + dec_loss + kld_loss

    def _posterior(self, enc: _Encoded, targets: Tensor) -> Tensor:
        a = targets.shape[0]
        n = a * OBS_LEN
        h_init = self.node_future_encoder_h(enc.feats).reshape(1, n, -1)
        h_init = torch.cat([h_init, torch.zeros_like(h_init)], dim=0)
        _, h_n = self.gt_goal_encoder(targets.reshape(n, PRED_LEN, 2), h_init)
        target_h = h_n.permute(1, 0, 2).reshape(a, OBS_LEN, -1)
        return self.q_z_xy(torch.cat([enc.dec_hidden, target_h], dim=-1))

    # ------------------------------------------------------------------ shared internals

    def _tensor(self, x: Any) -> Tensor:
        p = self.regressor.weight
        return torch.as_tensor(x, dtype=p.dtype, device=p.device)

    def _encode(self, hist: Tensor) -> _Encoded:
        """Run the encoder and goal estimator over the 8 history steps."""
        feats = motion_features(hist)
        state, goal_h = self._encoder_states(feats)
        goal_traj = self.regressor(self.goal_hidden_to_traj(goal_h))
        return _Encoded(feats, self.enc_to_dec_hidden(state), goal_traj, self._goal_gi(goal_h))

    def _encode_last(self, hist: Tensor) -> tuple[Tensor, Tensor]:
        """What the test decodes from: the last step's decoder state [A, 96] and goal gates
        [A, 12, 288] (the same values as :meth:`_encode`'s last step, the rest not computed)."""
        state, goal_h = self._encoder_states(motion_features(hist), keep_last=True)
        return self.enc_to_dec_hidden(state[:, -1]), self._goal_gi(goal_h[:, -1])

    def _encoder_states(self, feats: Tensor, keep_last: bool = False) -> tuple[Tensor, Tensor]:
        """Encoder states [A, 8, 96] and goal-estimator states [A, 8, 12, 24] of the motion
        features [A, 8, 4]; with ``keep_last`` only the last step's (shapes [A, 1, ...])."""
        cell = self.traj_enc_cell
        hid = self.hidden_size
        gi_x = F.linear(self.feature_extractor(feats), cell.weight_ih[:, :hid], cell.bias_ih)
        w_goal = cell.weight_ih[:, hid:]
        h = feats.new_zeros(feats.shape[0], hid)
        states, goals = [], []
        gi_steps = gi_x.unbind(1)
        gi = gi_steps[0]  # the first step's goal input is zero
        for t in range(OBS_LEN):
            h = gru_gates(gi, h, cell.weight_hh, cell.bias_hh)
            goal_h = self._goal_rollout(self.enc_to_goal_hidden(h))  # [A, 12, 24]
            if not keep_last or t + 1 == OBS_LEN:
                states.append(h)
                goals.append(goal_h)
            if t + 1 < OBS_LEN:
                gi = gi_steps[t + 1] + self._attend(self.goal_to_enc(goal_h)) @ w_goal.t()
        return torch.stack(states, dim=1), torch.stack(goals, dim=1)

    def _goal_gi(self, goal_h: Tensor) -> Tensor:
        """Goal part of the decoder GRU input gates (+ b_ih) [..., 12, 288] of every decoder
        step, from goal-estimator states [..., 12, 24]."""
        goal_dec = self._goal_per_decoder_step(self.goal_to_dec(goal_h))
        dcell = self.dec_cell
        return F.linear(goal_dec, dcell.weight_ih[:, : self.goal_size], dcell.bias_ih)

    def _goal_rollout(self, goal_hidden: Tensor) -> Tensor:
        """The 12 goal-estimator states [A, 12, 24], the first input being zero."""
        cell = self.goal_cell
        goal_input = goal_hidden.new_zeros(goal_hidden.shape)
        out = []
        for s in range(PRED_LEN):
            goal_hidden = cell(goal_input, goal_hidden)
            out.append(goal_hidden)
            if s + 1 < PRED_LEN:
                goal_input = self.goal_hidden_to_input(goal_hidden)
        return torch.stack(out, dim=1)

    def _attend(self, goals: Tensor) -> Tensor:
        """Attention pooling [..., 24] of goals [..., 12, 24] for the encoder."""
        w = torch.softmax(self.enc_goal_attn(torch.tanh(goals)).squeeze(-1), dim=-1)
        return (w.unsqueeze(-2) @ goals).squeeze(-2)

    def _goal_per_decoder_step(self, goals: Tensor) -> Tensor:
        """Goal input [..., 12, 24] of every decoder step from the goals [..., 12, 24].

        At decoder step s the goals before s are zeroed (as in SGNet), then attention-pooled.
        """
        ahead = torch.ones(PRED_LEN, PRED_LEN, dtype=torch.bool, device=goals.device).triu()
        scores = self.dec_goal_attn(torch.tanh(goals)).squeeze(-1)  # [..., 12]
        zero_score = self.dec_goal_attn(goals.new_zeros(1, self.goal_size)).reshape(())
        scores = torch.where(ahead, scores.unsqueeze(-2), zero_score)  # [..., 12 (s), 12 (j)]
        w = torch.softmax(scores, dim=-1) * ahead
        return w @ goals

    def _decoder_start(self, dec_hidden: Tensor, z: Tensor) -> Tensor:
        """Decoder start states [..., K, 96] from states [..., 96] and latents [..., K, 32]."""
        block = self.cvae_to_dec_hidden
        hid = self.hidden_size
        pre = block.first_partial(dec_hidden, 0, hid, bias=True).unsqueeze(-2)
        pre = pre + block.first_partial(z, hid, hid + self.latent_dim, bias=False)
        return block.after_first(pre)

    def _decode(self, h: Tensor, goal_gi: Tensor) -> Tensor:
        """Decode offsets [G, K, 12, 2] from start states [G, K, 96] (autograd-friendly)."""
        g, k, hid = h.shape
        cell = self.dec_cell
        w_in = cell.weight_ih[:, self.goal_size :]
        h = h.reshape(g * k, hid)
        states = []
        # unbind once: per-step slicing would back-propagate through 12 full-size zero tensors
        for goal_s in goal_gi.unsqueeze(1).unbind(2):  # 12 x [G, 1, 288]
            gi = F.linear(self.dec_hidden_to_input(h), w_in).view(g, k, -1) + goal_s
            h = gru_gates(gi.view(g * k, -1), h, cell.weight_hh, cell.bias_hh)
            states.append(h)
        out = self.regressor(torch.stack(states, dim=1))  # [G*K, 12, 2]
        return out.view(g, k, PRED_LEN, 2)

    def _decode_fast(self, h0: Tensor, goal_gi: Tensor) -> Tensor:
        """Same as :meth:`_decode`, without autograd, in place and in cache-sized chunks.

        Each gate is accumulated by matrix products straight into its own contiguous buffer
        (start values: biases and the per-group goal part), so the step needs few elementwise
        passes; ``tanh(x)`` is evaluated as ``2 sigmoid(2x) - 1`` (much faster on CPU than
        torch's tanh), and ``n + z (h - n)`` as one ``lerp``.
        """
        g, k, hid = h0.shape
        cell = self.dec_cell
        lin = self.dec_hidden_to_input.first
        norm = self.dec_hidden_to_input[1] if self.layer_norm else None
        out = h0.new_empty(g, k, PRED_LEN, 2)
        per = max(1, _CHUNK_ROWS * torch.get_num_threads() // k)
        with torch.no_grad():
            # the two products of h with a bias, [dec_hidden_to_input | n-gate part], in one
            w_h = torch.cat([lin.weight.t(), cell.weight_hh[2 * hid :].t().mul(2.0)], dim=1)
            b_h = torch.cat([lin.bias, cell.bias_hh[2 * hid :] * 2.0])  # x2: see tanh below
            w_h_rz = cell.weight_hh[: 2 * hid].t().contiguous()
            w_i_rz = cell.weight_ih[: 2 * hid, self.goal_size :].t().contiguous()
            w_i_n = cell.weight_ih[2 * hid :, self.goal_size :].t().mul(2.0).contiguous()
            start_rz = goal_gi[..., : 2 * hid] + cell.bias_hh[: 2 * hid]  # [G, 12, 192]
            start_n = goal_gi[..., 2 * hid :] * 2.0  # [G, 12, 96]
            for g0 in range(0, g, per):
                g1 = min(g, g0 + per)
                gc, n = g1 - g0, (g1 - g0) * k
                h = h0[g0:g1].reshape(n, hid)
                states = h0.new_empty(PRED_LEN, n, hid)
                rz = h0.new_empty(n, 2 * hid)
                cand = h0.new_empty(n, hid)
                for s in range(PRED_LEN):
                    both = torch.addmm(b_h, h, w_h)
                    d, gh_n = both[:, :hid], both[:, hid:]
                    if norm is not None:
                        d = F.layer_norm(d, norm.normalized_shape, norm.weight, norm.bias,
                                         norm.eps)
                    d = d.relu_()
                    rz.view(gc, k, -1).copy_(start_rz[g0:g1, s, None, :])
                    rz.addmm_(h, w_h_rz).addmm_(d, w_i_rz).sigmoid_()
                    cand.view(gc, k, -1).copy_(start_n[g0:g1, s, None, :])
                    # tanh(x) = 2 sigmoid(2x) - 1, the factor 2 being folded into the weights
                    cand.addmm_(d, w_i_n).addcmul_(rz[:, :hid], gh_n).sigmoid_()
                    cand.mul_(2.0).sub_(1.0)
                    h = torch.lerp(cand, h, rz[:, hid:], out=states[s])  # n + z (h - n)
                off = torch.addmm(self.regressor.bias, states.view(-1, hid),
                                  self.regressor.weight.t())
                out[g0:g1] = off.view(PRED_LEN, gc, k, 2).permute(1, 2, 0, 3)
        return out
