"""The ``naomi`` imputer: NAOMI (Liu et al. 2019, non-autoregressive multiresolution imputation)
as the T2FPV reference trains it for the imputation baseline (docs/reference.md, "Imputers").

Model (defaults = the reference: one resolution, GRU size 64, 2 layers, deterministic, no
adversarial stage; 84,610 trainable parameters):

* a forward ``GRU(2, 64, 2 layers)`` over the positions ``x_0 .. x_7`` of the (partly imputed)
  history, left to right;
* a backward ``GRU(3, 64, 2 layers)`` over ``[valid flag, position]`` of the detection history,
  right to left over steps 7 .. 1 (step 0 never enters it); ``b_k`` is its top-layer state after
  steps 7 .. k, and ``b_8 = 0``;
* one decoder per resolution, ``Linear(128, 64) + ReLU + Linear(64, 2)`` of ``[f_i, b_j]``
  (``f_i``: the forward top-layer state after ``x_0 .. x_i``), giving a position.

Inputs (reference facts):

* positions are absolute world coordinates in metres, not normalised and not relative;
* the reference feeds NAOMI the dataset's filled histories: a missing step carries the linear
  interpolation / extrapolation of the detection track (with valid flag 0), never zero.  The
  ``NaN`` of :attr:`SceneBatch.obs` are filled the same way
  (:func:`t2fpv_bench.interp.fill_linear`); a row without any valid point starts from the origin.

Decoding (the reference's ``sample``, non-autoregressive divide and conquer): scanning left to
right, let ``i`` be the last step whose point is known (observed or already imputed) with the
next step missing, and ``j`` the next known step after it (8 when none is left).  The point
imputed next is ``i + s``, ``s`` the largest power of two with ``2 s <= j - i`` and at most
the coarsest resolution's step ``2 ** (resolutions - 1)``, by the decoder of step ``s`` from
``[f_i, b_{i + 2 s}]``; it counts as known (valid flag 1) from then on.  With one resolution
``s = 1``: every missing point ``x_{t+1}`` comes from ``[f_t, b_{t+2}]``, in time order.
Consequences: a missing step 0 is never imputed (it keeps its linear extrapolation and starts
the forward GRU); missing steps after the last detection are imputed like any gap, against the
zero state ``b_8``.  Observed points are returned unchanged; ego rows are fully observed and
pass through.  The reference decodes one group of agents sharing a validity pattern at a time;
here every agent is decoded at once (the same numbers): for each forward step ``t`` at most
``resolutions`` rounds, each agent imputing one point of the gap after ``t`` when it has one.

Training (the reference's ``run_epoch``): the input is the dataset's detection history with its
real missing patterns, the target the ground-truth history, the loss the mean over agents (ego
rows included) of the 8-step ADE.  With teacher forcing the forward GRU runs over the
ground-truth history and every step 1 .. 7 (observed ones too) is predicted from
``[f_{t-1}, b_{t+1}]``, step 0 being the input's; without it the loss is the ADE of the decoded
history (observed points kept), gradients flowing through the decoding.  Schedule: Adam,
lr 1e-3 divided by 10 from epoch 25 (the reference divides when the 1-based epoch equals
``epochs // 2``), 50 epochs, gradient clip 10, teacher forcing off from epoch 33
(``epochs * 2 // 3``), the best checkpoint chosen by validation history ADE only once teacher
forcing is off.  :meth:`NAOMIImputer.on_epoch_start` follows the schedule scaled to the run.

Options beyond the reference:

* ``resolutions > 1``: the original paper's multiresolution decoders, steps 1, 2, 4, ...
  After a point is imputed the backward states are recomputed from the updated history
  (missing steps fed as in the first pass; the reference code, inherited from NAOMI's, feeds
  zeros there, which is the same input only when missing positions are zero).  The reference's
  teacher-forced loss only ever reaches the step-1 decoder; here every coarser decoder adds its
  mean point error (its step-``s`` prediction of ``x_{t+s}`` from ``[f_t, b_{t+2s}]`` for every
  ``t`` that fits) to the teacher-forced loss, as the NAOMI paper trains every resolution.
* ``extra_mask > 0``: in training, every valid detection point (never the ego's) is hidden with
  this probability on top of the real missing pattern; a row that would keep fewer than 3
  valid points (the dataset's minimum) keeps its own pattern.  The reference trains on the real
  patterns only (its random-mask code is commented out).

* ``coords``: the frame NAOMI reads positions in.  ``faithful`` (default, the reference):
  absolute world coordinates.  ``relative``: every row's positions minus the mean of its valid
  (observed) history points; ``last``: minus its last valid point.  The same per-row offset is
  taken from the input and the ground truth in training and added back to the imputed points,
  so the model never sees where in the world a scene lies (on the hotel fold 94 % of the test
  points lie outside the training scenes' coordinate range).  A row without a valid point keeps
  offset 0; ego rows are fully observed and pass through whatever the frame.  The offset is
  computed from the training-time pattern (after ``extra_mask``), as at test time.

Not reproduced: the reference builds a new Adam optimiser every epoch (its moments restart each
epoch); the harness's training loop keeps one optimiser for the whole stage.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from t2fpv_bench.api import Imputer, TrainingSpec
from t2fpv_bench.batch import OBS_LEN, SceneBatch, TrainingBatch
from t2fpv_bench.interp import fill_linear
from t2fpv_bench.nn import MLP

#: 1-based reference epoch from which the learning rate is divided by 10 (50 // 2).
LR_DROP_EPOCH = 25
#: 1-based reference epoch from which teacher forcing is off (50 * 2 // 3).
TEACHER_FORCING_OFF_EPOCH = 33
#: Fewest valid points a detection row keeps under ``extra_mask`` (the dataset's minimum).
MIN_VALID = 3
#: The coordinate frames of the ``coords`` option (``faithful`` = the reference's world frame).
COORDS = ("faithful", "relative", "last")


class NAOMIImputer(nn.Module, Imputer):
    """Bidirectional-GRU imputer decoding the missing points of every history
    non-autoregressively, gap by gap; observed points are kept."""

    name: ClassVar[str] = "naomi"
    version: ClassVar[str] = "1.0"
    api_version: ClassVar[int] = 1
    keeps_observed: ClassVar[bool] = True
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(
        optimizer="Adam", lr=1e-3, weight_decay=0.0, epochs=50, grad_clip=10.0,
        lr_schedule=((LR_DROP_EPOCH, 0.1),), select_from=TEACHER_FORCING_OFF_EPOCH,
    )

    def __init__(self, resolutions: int = 1, extra_mask: float = 0.0, hidden_size: int = 64,
                 num_layers: int = 2, decoder_size: int = 64, coords: str = "faithful") -> None:
        super().__init__()
        if coords not in COORDS:
            raise ValueError(f"NAOMI coords must be one of {', '.join(COORDS)}, got {coords!r}")
        if not 1 <= int(resolutions) <= 3:
            raise ValueError(f"NAOMI resolutions must be 1, 2 or 3 (steps up to 4 fit an "
                             f"{OBS_LEN}-step history), got {resolutions}")
        if not 0.0 <= float(extra_mask) < 1.0:
            raise ValueError(f"NAOMI extra_mask must lie in [0, 1), got {extra_mask}")
        if min(int(hidden_size), int(num_layers), int(decoder_size)) < 1:
            raise ValueError(f"NAOMI hidden_size, num_layers and decoder_size must be >= 1, got "
                             f"{hidden_size}, {num_layers}, {decoder_size}")
        self.resolutions = int(resolutions)
        self.extra_mask = float(extra_mask)
        self.hidden_size = int(hidden_size)
        self.num_layers = int(num_layers)
        self.decoder_size = int(decoder_size)
        self.coords = str(coords)
        hid = self.hidden_size
        self.gru = nn.GRU(2, hid, self.num_layers)
        self.back_gru = nn.GRU(3, hid, self.num_layers)
        #: ``decoders[r]`` imputes at step ``2 ** r`` (resolution r).
        self.decoders = nn.ModuleList(
            MLP([2 * hid, self.decoder_size, 2], activation="relu", layer_norm=False)
            for _ in range(self.resolutions)
        )
        #: Teacher forcing in :meth:`loss`; set per epoch by :meth:`on_epoch_start`.
        self.teacher_forcing = True

    # ------------------------------------------------------------------ plugin API

    def on_epoch_start(self, epoch: int, epochs: int) -> None:
        """Teacher forcing on before the (scaled) epoch 33 of 50, off from it on."""
        spec = type(self).training_spec
        off_from = min(int(epochs), spec.scale_epoch(TEACHER_FORCING_OFF_EPOCH, epochs))
        self.teacher_forcing = int(epoch) < off_from

    def impute(self, batch: SceneBatch) -> Tensor:
        """Imputed history [A, 8, 2] (dtype of ``batch.obs``): observed points unchanged."""
        obs = torch.as_tensor(batch.obs)
        valid = torch.as_tensor(batch.valid, device=obs.device).bool()
        with torch.no_grad():
            known = self._tensor(valid).bool()
            pos = self._filled(self._tensor(obs), known)
            origin = self.origin(pos, known)
            out = self.decode(pos - origin, known) + origin
        return torch.where(valid[..., None], obs, out.to(device=obs.device, dtype=obs.dtype))

    def loss(self, batch: TrainingBatch) -> Tensor:
        """Mean over agents of the 8-step ADE to the ground-truth history (scalar)."""
        obs = self._tensor(batch.obs)
        valid = self._tensor(batch.valid).bool()
        gt = self._tensor(batch.gt_hist)
        if self.training and self.extra_mask > 0:
            valid = self.training_mask(valid, self._tensor(batch.is_ego).bool())
            obs = torch.where(valid[..., None], obs, torch.full_like(obs, float("nan")))
        pos = self._filled(obs, valid)
        origin = self.origin(pos, valid)
        pos, gt = pos - origin, gt - origin
        if not self.teacher_forcing:
            return _ade(self.decode(pos, valid), gt)
        preds = self.teacher_forced(gt, pos, valid)
        loss = _ade(torch.cat([pos[:, :1], preds[0]], dim=1), gt)
        for r, pred in enumerate(preds[1:], start=1):
            step = 2**r
            target = gt[:, step : step + pred.shape[1]]
            loss = loss + (pred - target).norm(dim=-1).mean()
        return loss

    # ------------------------------------------------------------------ model

    def backward_states(self, pos: Tensor, known: Tensor) -> Tensor:
        """Top-layer backward states ``b_0 .. b_8`` [9, A, H] of ``[known, pos]`` (``b_0`` and
        ``b_8`` zero; ``b_k`` summarises steps k .. 7)."""
        x = torch.cat([known[..., None].to(pos.dtype), pos], dim=-1)  # [A, 8, 3]
        out, _ = self.back_gru(x[:, 1:].flip(1).transpose(0, 1))  # steps 7 .. 1
        zero = pos.new_zeros(1, pos.shape[0], self.hidden_size)
        return torch.cat([zero, out.flip(0), zero], dim=0)

    def teacher_forced(self, gt: Tensor, pos: Tensor, known: Tensor) -> list[Tensor]:
        """Teacher-forced predictions per resolution r: [A, 9 - 2 s, 2] for steps
        ``s .. 8 - s`` (``s = 2 ** r``), from the forward states over ``gt`` [A, 8, 2]."""
        fwd, _ = self.gru(gt[:, : OBS_LEN - 1].transpose(0, 1))  # f_0 .. f_6
        back = self.backward_states(pos, known)
        preds = []
        for r, dec in enumerate(self.decoders):
            s = 2**r
            n = OBS_LEN + 1 - 2 * s  # t = 0 .. 8 - 2s
            preds.append(dec(torch.cat([fwd[:n], back[2 * s :]], dim=-1)).transpose(0, 1))
        return preds

    def decode(self, pos: Tensor, known: Tensor) -> Tensor:
        """Non-autoregressive decoding [A, 8, 2] of the filled history ``pos`` [A, 8, 2]:
        points where ``known`` [A, 8] is True are kept, the others imputed."""
        xs = list(pos.unbind(1))
        ks = list(known.bool().unbind(1))
        back = self.backward_states(pos, known)
        h = None
        last = self.resolutions - 1
        for t in range(OBS_LEN - 1):
            out, h = self.gru(xs[t][None], h)
            f_t = out[0]
            for rnd in range(self.resolutions):
                ahead = torch.stack(ks[t + 1 :], dim=1)  # [A, 7 - t]
                need = ~ahead[:, 0]
                nxt = torch.where(ahead.any(dim=1), ahead.to(torch.uint8).argmax(dim=1),
                                  ahead.shape[1]) + (t + 1)
                gap = nxt - t
                level = torch.zeros_like(gap)
                for r in range(1, self.resolutions):
                    level = torch.where(gap >= 2 ** (r + 1), r, level)
                for r, dec in enumerate(self.decoders):
                    s = 2**r
                    if t + 2 * s > OBS_LEN:
                        break
                    pick = need & (level == r)
                    cand = dec(torch.cat([f_t, back[t + 2 * s]], dim=-1))
                    xs[t + s] = torch.where(pick[:, None], cand, xs[t + s])
                    ks[t + s] = ks[t + s] | pick
                if rnd < last:  # a coarse point changes the backward states left of it
                    back = self.backward_states(torch.stack(xs, 1), torch.stack(ks, 1))
        return torch.stack(xs, dim=1)

    def origin(self, pos: Tensor, known: Tensor) -> Tensor:
        """Per-row offset [A, 1, 2] subtracted from the positions under ``coords``: zero
        (``faithful``), the mean of the known points (``relative``) or the last known point
        (``last``) of ``pos`` [A, 8, 2]; zero for a row with no known point."""
        known = known.bool()
        if self.coords == "faithful":
            return pos.new_zeros(pos.shape[0], 1, 2)
        w = known.to(pos.dtype)[..., None]  # [A, 8, 1]
        if self.coords == "last":
            steps = torch.arange(pos.shape[1], device=pos.device)
            last = torch.where(known, steps, -1).max(dim=1).values  # -1: no known point
            w = (steps[None] == last[:, None]).to(pos.dtype)[..., None]
        total = (pos * w).sum(dim=1, keepdim=True)
        return total / w.sum(dim=1, keepdim=True).clamp(min=1.0)

    def training_mask(self, valid: Tensor, is_ego: Tensor) -> Tensor:
        """``valid`` [A, 8] with each valid non-ego point hidden with probability
        ``extra_mask`` (torch's RNG); rows left with fewer than 3 valid points keep theirs."""
        hide = (torch.rand(valid.shape, device=valid.device) < self.extra_mask) & valid
        hide = hide & ~is_ego[:, None]
        out = valid & ~hide
        short = out.sum(dim=1) < MIN_VALID
        return torch.where(short[:, None], valid, out)

    # ------------------------------------------------------------------ internals

    def _filled(self, obs: Tensor, valid: Tensor) -> Tensor:
        """The linearly filled history in the model's dtype; rows with no valid point -> 0."""
        filled = fill_linear(obs.detach().cpu().numpy(), valid.detach().cpu().numpy())
        out = torch.as_tensor(filled, dtype=self._dtype(), device=obs.device)
        return torch.nan_to_num(out, nan=0.0)

    def _dtype(self) -> torch.dtype:
        return self.gru.weight_hh_l0.dtype

    def _tensor(self, x: Any) -> Tensor:
        p = self.gru.weight_hh_l0
        t = torch.as_tensor(x, device=p.device)
        return t.to(p.dtype) if t.is_floating_point() else t


def _ade(hist: Tensor, gt: Tensor) -> Tensor:
    """Mean over agents of the mean L2 error over the steps of ``hist`` [A, T, 2]."""
    return (hist - gt).norm(dim=-1).mean(dim=1).mean()
