"""CoFE, correction of FPV errors (T2FPV paper, section V), as the reference implements it.

CoFE refines an imputed history [A, 8, 2].  It works on displacements ``d_0 = 0``,
``d_t = x_t - x_{t-1}``:

* encoder, per step: ``MLP1`` 2 -> 96 -> 96 of the displacement, concatenated with the top
  hidden state (96), ``MLP2`` 192 -> [96, 64] -> 96, then ``GRU(96, 96, 2 layers)``;
* decoder: 8 steps from the encoder's final state; ``MLP3`` 96 -> [64, 96] -> 2 of the top
  hidden state gives the displacement of the step, fed back through ``MLP1`` (same weights) into a
  second ``GRU(96, 96, 2 layers)``;
* output: ``x_0 + cumsum(d_hat)``.  Only missing (invalid) points take CoFE's value; observed
  points keep theirs and the ego rows are returned unchanged (``replace="missing"``).

MLP blocks are ``Linear + LayerNorm + leaky ReLU`` (last layer linear), the reference's
``layer_norm: true`` configuration.  Loss: the sum over the 8 steps of the RMSE between the
decoded and the ground-truth displacements over all agents of the batch (ego included).

``mode="faithful"`` (default) reproduces the reference's "end-to-end" training, in which the
corrected history handed on to the predictor is detached, so no predictor gradient reaches CoFE;
``mode="e2e"`` keeps the graph (true end-to-end training, as the paper's text describes).

The paper's CoFE ablation (Table V, docs/reference.md) as two more options, both recorded in
the plugin config:

* ``stage``: ``joint`` (default, the reference) trains CoFE with the predictor on the summed
  loss; ``separate`` trains it first, alone, on its own loss over the imputer's histories
  (selected by validation history error), then freezes it while the predictor trains
  (:func:`t2fpv_bench.runs.stages.train_corrector_alone`).  ``separate`` with ``mode="e2e"`` is
  refused: no predictor gradient can reach a frozen corrector.
* ``replace``: ``missing`` (default, the reference, the paper's "impute only") hands on CoFE's
  points only where the history was missing; ``all`` hands on CoFE's value of every point of a
  detection row, observed ones included (the ego rows stay as they are).

Table V's rows: separately + every point = ``stage=separate, replace=all``; separately + only
missing = ``stage=separate``; E2E + every point = ``replace=all``; E2E + only missing = the
defaults ("E2E" = ``stage=joint``, in the reference's detached ``mode="faithful"`` or, with
predictor gradients into CoFE, ``mode="e2e"``).

Trainable parameters: 277,538 (``layer_norm=True``), 276,706 without.  The reference also holds
an unused ``LayerNorm`` after the last layer of each MLP (388 more parameters, never applied);
they are left out.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from t2fpv_bench.api import Corrector
from t2fpv_bench.batch import OBS_LEN, SceneBatch, TrainingBatch
from t2fpv_bench.nn import MLP

MODES = ("faithful", "e2e")
#: ``stage`` choices: trained with the predictor, or before it, alone, then frozen.
STAGES = ("joint", "separate")
#: ``replace`` choices: which points of a detection row take CoFE's value.
REPLACE = ("missing", "all")


class CoFE(nn.Module, Corrector):
    """Encoder-decoder GRU that re-estimates the missing points of an imputed history."""

    name: ClassVar[str] = "cofe"
    version: ClassVar[str] = "1.0"
    api_version: ClassVar[int] = 1
    keeps_observed: ClassVar[bool] = True
    keeps_ego: ClassVar[bool] = True

    def __init__(self, mode: str = "faithful", layer_norm: bool = True, stage: str = "joint",
                 replace: str = "missing") -> None:
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"CoFE mode must be one of {MODES}, got {mode!r}")
        if stage not in STAGES:
            raise ValueError(f"CoFE stage must be one of {STAGES}, got {stage!r}")
        if replace not in REPLACE:
            raise ValueError(f"CoFE replace must be one of {REPLACE}, got {replace!r}")
        if stage == "separate" and mode == "e2e":
            raise ValueError("CoFE stage='separate' contradicts mode='e2e' (a corrector "
                             "trained separately is frozen: no predictor gradient reaches it)")
        self.mode = mode
        self.stage = stage
        self.replace = replace
        #: observed points pass through unchanged only when CoFE replaces the missing ones
        self.keeps_observed = replace == "missing"
        self.layer_norm = bool(layer_norm)
        hid = 96
        self.hidden_size = hid
        self.f_offset = MLP([2, hid, hid], layer_norm=self.layer_norm)
        self.corr_enc = MLP([2 * hid, 96, 64, hid], layer_norm=self.layer_norm)
        self.corr_dec = MLP([hid, 64, 96, 2], layer_norm=self.layer_norm)
        self.corr_rnn = nn.GRU(hid, hid, num_layers=2)
        self.corr_dec_rnn = nn.GRU(hid, hid, num_layers=2)

    @property
    def trains_separately(self) -> bool:
        """True when CoFE trains before the predictor, alone, and is then frozen."""
        return self.stage == "separate"

    @property
    def detach_output(self) -> bool:
        """True when the corrected history handed to the predictor carries no gradient."""
        return self.mode == "faithful"

    # ------------------------------------------------------------------ plugin API

    def correct(self, batch: SceneBatch, history: Any) -> Tensor:
        """Corrected history [A, 8, 2]: CoFE's points where missing (every detection point
        with ``replace="all"``), the input elsewhere."""
        with torch.no_grad():
            hist = self._tensor(history)
            _, corrected = self.refine(hist)
            return self._merge(batch, hist, corrected)

    def loss(self, batch: TrainingBatch, history: Any) -> tuple[Tensor, Tensor]:
        """``(loss, corrected history)``; the history is detached in ``faithful`` mode."""
        hist = self._tensor(history)
        disp, corrected = self.refine(hist)
        gt = self._tensor(batch.gt_hist)
        gt_disp = torch.diff(gt, dim=1, prepend=gt[:, :1])
        loss = (disp - gt_disp).pow(2).mean(dim=(0, 2)).sqrt().sum()
        out = self._merge(batch, hist, corrected)
        return loss, (out.detach() if self.detach_output else out)

    # ------------------------------------------------------------------ internals

    def refine(self, hist: Tensor) -> tuple[Tensor, Tensor]:
        """CoFE's displacements [A, 8, 2] and absolute history [A, 8, 2] for every point."""
        a = hist.shape[0]
        disp_in = torch.diff(hist, dim=1, prepend=hist[:, :1])
        hid = self.hidden_size
        enc = self.corr_enc
        # first layer of MLP2 on [MLP1(d_t), h_top], split so nothing is concatenated per step
        pre_feat = enc.first_partial(self.f_offset(disp_in), 0, hid, bias=True)
        h = hist.new_zeros(2, a, hid)
        for pre_t in pre_feat.unbind(1):
            x = enc.after_first(pre_t + enc.first_partial(h[-1], hid, 2 * hid, False))
            _, h = self.corr_rnn(x.unsqueeze(0), h)
        steps = []
        for _ in range(OBS_LEN):
            d = self.corr_dec(h[-1])
            steps.append(d)
            _, h = self.corr_dec_rnn(self.f_offset(d).unsqueeze(0), h)
        disp = torch.stack(steps, dim=1)
        return disp, hist[:, :1] + torch.cumsum(disp, dim=1)

    def _merge(self, batch: SceneBatch, hist: Tensor, corrected: Tensor) -> Tensor:
        keep = self._tensor(batch.is_ego).bool()[:, None].expand(hist.shape[:2])
        if self.replace == "missing":
            keep = keep | self._tensor(batch.valid).bool()
        return torch.where(keep[..., None], hist, corrected)

    def _tensor(self, x: Any) -> Tensor:
        p = self.corr_dec.first.weight
        t = torch.as_tensor(x, device=p.device)
        return t.to(p.dtype) if t.is_floating_point() else t
