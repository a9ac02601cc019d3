"""EgoFix: a corrector that learns what the ego's camera geometry reveals about FPV errors.

Not from the paper: a small, fast alternative to CoFE (:mod:`t2fpv_bench.correctors.cofe`).
The first-person-view errors of the T2FPV-ETH histories are not random: a new track starts with
a lag (its first step is short), and the simulated detector's range is biased long at close
range.  Both depend on where the point lies relative to the ego's camera, which the inference
batch already holds (row 0 of every scene is the ego, with its own history and heading).  CoFE
cannot use this: it sees one row's displacements and anchors them at the first imputed point.

Per non-ego row, EgoFix builds one feature vector from its 8 imputed steps and passes it through
an MLP (``Linear + LayerNorm + leaky ReLU``, hidden 128, two hidden layers) that returns 8 points:

* frame: the ego's camera at the last observed step (origin the ego's position at t = 8, x along
  its heading); with ``"ego"`` left out of ``inputs``, the row's mean observed point with the
  world's axes (the ego's pose then stays unseen);
* ``"track"`` (always): the imputed points in that frame (scaled by :data:`SCALE`), the valid
  mask, and each step's place relative to the observed points (before the first, between, after
  the last: missing points are mostly extrapolated);
* ``"ego"``: the ego's own history in that frame and its heading at every step (cos, sin of the
  angle relative to the frame);
* ``"geometry"``: range (scaled) and bearing (cos, sin) of every point from the ego's camera at
  that step, the quantities a detector's errors depend on;
* ``"det_heading"``: the detector's heading of the row's pedestrian at every observed step
  (cos, sin relative to the frame; 0 where missing): the direction of walking, which a young
  track's short first steps hardly show;
* ``"shape"``: the imputed points relative to the row's last observed point, in metres (the
  track at the scale of a step, not of the ego's range);
* ``"motion"`` (per row): the velocity of the first two and of the last two observed points (m
  per step: what the linear fill extrapolates with), and the first and last observed points.

Version 1's inputs were ``"track+ego+geometry"`` (``inputs="track+ego+geometry"
mirror=false`` is its model).  With ``mirror`` (default), training sees a random half of the rows
in the mirror image of their frame (lateral coordinates and angles negated, the output mirrored
back): the camera, detector and tracker are left-right symmetric, so this doubles the data at no
cost; inference never mirrors.

``output="residual"`` (default) adds the MLP's output to the imputed points (anchored at the
imputer's fill); ``output="absolute"`` takes it as the points themselves (unanchored).
``replace="missing"`` (default) replaces only missing points (``keeps_observed``);
``replace="all"`` lets it correct observed points too.  Ego rows are always returned unchanged.
Trained jointly with a predictor, the corrected history handed on is detached (EgoFix learns from
its own loss only, like the faithful CoFE) unless ``e2e=True``.  ``stage="joint"`` (default)
trains it in the predictor's stage, with the predictor's optimiser and rate (one optimiser for
both: VRNN's 1e-4 at ``fast``, a thirtieth of EgoFix's own 3e-3); ``stage="separate"`` trains it
first, alone, under its own training spec (as ``impute --corrector egofix`` does), then freezes
it (:func:`t2fpv_bench.runs.stages.train_corrector_alone`); ``separate`` with ``e2e=True`` is
refused.

Loss: the mean Euclidean distance to the ground-truth history over the points it replaces (the
history-error metric itself).  Trainable parameters with the defaults: 37,648 (32,528 with
version 1's ``inputs="track+ego+geometry"``, 25,360 with ``inputs="track"``).  Every choice of
version 2 was made on the validation splits' history error (docs/egofix.md).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from t2fpv_bench.api import Corrector, TrainingSpec
from t2fpv_bench.batch import OBS_LEN, SceneBatch, TrainingBatch
from t2fpv_bench.nn import MLP

#: Metres per unit of the network's position inputs and outputs.
SCALE = 5.0
#: Feature groups a model can be given; ``"track"`` is always one of them.
INPUT_GROUPS = ("track", "ego", "geometry", "det_heading", "shape", "motion")
#: Features per history step of each group.
GROUP_WIDTH = {"track": 6, "ego": 4, "geometry": 3, "det_heading": 2, "shape": 2, "motion": 0}
#: Features per row (not per step) of each group.
ROW_WIDTH = {"track": 0, "ego": 0, "geometry": 0, "det_heading": 0, "shape": 0, "motion": 8}
#: The default feature groups (version 2); version 1's were ``"track+ego+geometry"``.
DEFAULT_INPUTS = "track+ego+geometry+det_heading+shape+motion"
OUTPUTS = ("residual", "absolute")
REPLACE = ("missing", "all")
#: ``stage`` choices: trained in the predictor's stage, or before it, alone, then frozen.
STAGES = ("joint", "separate")


def parse_inputs(inputs: str) -> tuple[str, ...]:
    """The feature groups of an ``inputs`` option such as ``"track+ego"``, in canonical order."""
    groups = {g.strip() for g in str(inputs).split("+") if g.strip()}
    unknown = sorted(groups - set(INPUT_GROUPS))
    if unknown or "track" not in groups:
        raise ValueError(f"EgoFix inputs must be '+'-joined groups of {INPUT_GROUPS} including "
                         f"'track', got {inputs!r}")
    return tuple(g for g in INPUT_GROUPS if g in groups)


class EgoFix(nn.Module, Corrector):
    """MLP over a row's imputed history in the ego's camera frame, with the ego's pose, the
    range and bearing of every point, the detector's headings, the row's shape and its end
    velocities; corrects the missing (or all) points of detection rows."""

    name: ClassVar[str] = "egofix"
    version: ClassVar[str] = "2.0"
    api_version: ClassVar[int] = 1
    keeps_observed: ClassVar[bool] = True
    keeps_ego: ClassVar[bool] = True
    #: Version 2: three times version 1's rate, a tenth of it from 70 % of the epochs on
    #: (epoch 35 of 50; 9 of `fast`'s 12); version 1 kept a constant 1e-3.
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(optimizer="Adam", lr=3e-3,
                                                    weight_decay=0.0, epochs=50,
                                                    lr_schedule=((35, 0.1),))

    def __init__(self, inputs: str = DEFAULT_INPUTS, output: str = "residual",
                 replace: str = "missing", hidden_size: int = 128, e2e: bool = False,
                 mirror: bool = True, stage: str = "joint") -> None:
        super().__init__()
        if stage not in STAGES:
            raise ValueError(f"EgoFix stage must be one of {STAGES}, got {stage!r}")
        if output not in OUTPUTS:
            raise ValueError(f"EgoFix output must be one of {OUTPUTS}, got {output!r}")
        if replace not in REPLACE:
            raise ValueError(f"EgoFix replace must be one of {REPLACE}, got {replace!r}")
        if not 1 <= int(hidden_size) <= 4096:
            raise ValueError(f"EgoFix hidden_size must lie in [1, 4096], got {hidden_size!r}")
        self.groups = parse_inputs(inputs)
        self.inputs = "+".join(self.groups)
        self.output = output
        self.replace = replace
        self.hidden_size = int(hidden_size)
        for key, value in (("e2e", e2e), ("mirror", mirror)):
            if not isinstance(value, bool):
                raise ValueError(f"EgoFix {key} must be true or false, got {value!r}")
        if stage == "separate" and e2e:
            raise ValueError("EgoFix stage='separate' contradicts e2e=True (a corrector trained "
                             "separately is frozen: no predictor gradient reaches it)")
        self.e2e = e2e
        self.mirror = mirror
        self.stage = stage
        # an instance that corrects observed points must not promise to keep them
        self.keeps_observed = replace == "missing"
        width = sum(OBS_LEN * GROUP_WIDTH[g] + ROW_WIDTH[g] for g in self.groups)
        self.net = MLP([width, self.hidden_size, self.hidden_size, OBS_LEN * 2])

    def get_config(self) -> dict[str, Any]:
        """The constructor arguments (recorded in every result record); ``stage`` only when it
        is ``separate``, so that the records made before the option read as they did."""
        config = {"inputs": self.inputs, "output": self.output, "replace": self.replace,
                  "hidden_size": self.hidden_size, "e2e": self.e2e, "mirror": self.mirror}
        return config if self.stage == "joint" else {**config, "stage": self.stage}

    @property
    def trains_separately(self) -> bool:
        """True when EgoFix trains before the predictor, alone, and is then frozen."""
        return self.stage == "separate"

    # ------------------------------------------------------------------ plugin API

    def correct(self, batch: SceneBatch, history: Any) -> Tensor:
        """Corrected history [A, 8, 2]: EgoFix's points where it replaces, the input elsewhere."""
        with torch.no_grad():
            return self._corrected(batch, self._tensor(history))[0]

    def loss(self, batch: TrainingBatch, history: Any) -> tuple[Tensor, Tensor]:
        """``(loss, corrected history)``: mean distance to the GT over the replaced points; the
        history carries the graph only with ``e2e``.  In training mode with ``mirror``, a random
        half of the rows is seen in the mirror image of its camera frame (:meth:`features`)."""
        hist = self._tensor(history)
        flip = None
        if self.mirror and self.training:
            draw = torch.rand(hist.shape[0], device=hist.device) < 0.5
            flip = torch.where(draw, -1.0, 1.0).to(hist.dtype)
        out, replaced = self._corrected(batch, hist, flip)
        gt = self._tensor(batch.gt_hist)
        dist = torch.sqrt((out - gt).pow(2).sum(-1) + 1e-9)  # [A, 8]
        n = replaced.sum()
        loss = (dist * replaced).sum() / n.clamp(min=1)
        return loss, (out if self.e2e else out.detach())

    # ------------------------------------------------------------------ internals

    def _corrected(self, batch: SceneBatch, hist: Tensor,
                   flip: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """The merged history [A, 8, 2] and the mask of replaced points [A, 8]."""
        valid = self._tensor(batch.valid).bool()
        is_ego = self._tensor(batch.is_ego).bool()
        feats, origin, rot = self.features(batch, hist, flip)
        raw = self.net(feats).view(-1, OBS_LEN, 2)
        axes = _axes(hist, flip)
        if self.output == "residual":
            local = _rotate(hist - origin[:, None], rot, inverse=True) * axes / SCALE + raw
        else:
            local = raw
        points = origin[:, None] + _rotate(local * axes * SCALE, rot)
        replaced = ~is_ego[:, None] & (~valid if self.replace == "missing" else
                                       torch.ones_like(valid))
        return torch.where(replaced[..., None], points, hist), replaced

    def features(self, batch: SceneBatch, hist: Tensor,
                 flip: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Per-row input vectors [A, F], the frame's origin [A, 2] and its (cos, sin) [A, 2].

        ``flip`` [A] (+1 or -1 per row; None: +1) mirrors a row's frame about its x axis (the
        camera's optical axis with ``"ego"``): every lateral coordinate and every angle of that
        row's features changes sign, as if the whole scene were seen in a mirror.  The
        perception is left-right symmetric, so a mirrored row is as likely as the row itself.
        """
        valid = self._tensor(batch.valid).bool()
        start = self._tensor(batch.scene_start).long()
        counts = start[1:] - start[:-1]
        ego_row = torch.repeat_interleave(start[:-1], counts)  # [A] the scene's ego row
        ego_hist = hist[ego_row]  # [A, 8, 2] (ego points are always observed)
        heading = self._tensor(batch.heading)
        ego_head = torch.nan_to_num(heading[ego_row])  # [A, 8]
        vf = valid.to(hist.dtype)
        if "ego" in self.groups:
            origin = ego_hist[:, -1]
            angle = ego_head[:, -1]
        else:
            n = vf.sum(1, keepdim=True).clamp(min=1)
            origin = (torch.nan_to_num(hist) * vf[..., None]).sum(1) / n
            angle = torch.zeros_like(origin[:, 0])
        rot = torch.stack([torch.cos(angle), torch.sin(angle)], dim=-1)
        axes = _axes(hist, flip)
        sign = axes[..., 1]  # [A, 1]: the sign of every angle in the (mirrored) frame

        def to_frame(xy: Tensor) -> Tensor:  # metres
            return _rotate(xy - origin[:, None], rot, inverse=True) * axes

        local_m = to_frame(hist)
        local = local_m / SCALE
        # where each step lies relative to the observed ones
        steps = torch.arange(OBS_LEN, device=hist.device)
        any_valid = valid.any(1, keepdim=True)
        first = torch.where(any_valid, valid.int().argmax(1, keepdim=True), OBS_LEN)
        last = torch.where(any_valid, OBS_LEN - 1 - valid.flip(1).int().argmax(1, keepdim=True),
                           -1)
        before = (steps < first).to(hist.dtype)
        after = (steps > last).to(hist.dtype)
        between = (~valid).to(hist.dtype) * (1 - before) * (1 - after)
        parts = [local, vf[..., None], before[..., None], between[..., None], after[..., None]]
        if "ego" in self.groups:
            rel = sign * (ego_head - angle[:, None])
            parts += [to_frame(ego_hist) / SCALE, torch.cos(rel)[..., None],
                      torch.sin(rel)[..., None]]
        if "geometry" in self.groups:
            d = hist - ego_hist  # [A, 8, 2] from the ego's camera at each step
            rng = torch.sqrt(d.pow(2).sum(-1) + 1e-12)
            bearing = sign * (torch.atan2(d[..., 1], d[..., 0]) - ego_head)
            parts += [(rng / SCALE)[..., None], torch.cos(bearing)[..., None],
                      torch.sin(bearing)[..., None]]
        if "det_heading" in self.groups:
            # the detector's heading of this row's pedestrian where observed (0 elsewhere)
            seen = valid & torch.isfinite(heading)
            rel = sign * (torch.nan_to_num(heading) - angle[:, None])
            parts += [torch.where(seen, torch.cos(rel), 0.0)[..., None],
                      torch.where(seen, torch.sin(rel), 0.0)[..., None]]
        if "shape" in self.groups:
            # the row's points relative to its last observed point, in metres: the shape of
            # the track at the scale of a step, which the frame's coordinates bury in its range
            rows = torch.arange(hist.shape[0], device=hist.device)
            anchor = local_m[rows, last[:, 0].clamp(min=0)]
            parts.append(local_m - anchor[:, None])
        per_step = torch.cat(parts, dim=-1).flatten(1)
        per_row = []
        if "motion" in self.groups:
            per_row.append(_end_motion(local_m, valid))
        feats = torch.cat([per_step, *per_row], dim=-1)
        return torch.nan_to_num(feats), origin, rot

    def _tensor(self, x: Any) -> Tensor:
        p = self.net.first.weight
        t = torch.as_tensor(x, device=p.device)
        return t.to(p.dtype) if t.is_floating_point() else t


def _axes(hist: Tensor, flip: Tensor | None) -> Tensor:
    """The frame's axis signs [A, 1, 2]: (1, 1), or (1, -1) for a mirrored row."""
    axes = torch.ones(hist.shape[0], 1, 2, dtype=hist.dtype, device=hist.device)
    if flip is not None:
        axes[:, 0, 1] = flip
    return axes


def _end_motion(local: Tensor, valid: Tensor) -> Tensor:
    """The ``"motion"`` features [A, 8] of rows with points ``local`` [A, 8, 2] (frame metres):
    the velocity (m per step) of the first two and of the last two observed points, the ones the
    linear fill extrapolates from (0 for a row with fewer than two), then the first and the
    last observed point (scaled by :data:`SCALE`)."""
    a = local.shape[0]
    rows = torch.arange(a, device=local.device)
    count = valid.sum(1)
    order = torch.argsort((~valid).int(), dim=1, stable=True)  # observed steps first, in order
    f0 = order[:, 0]
    f1 = order[:, 1]
    l0 = order[rows, (count - 1).clamp(min=0)]
    l1 = order[rows, (count - 2).clamp(min=0)]
    two = (count >= 2)[:, None].to(local.dtype)
    v_first = (local[rows, f1] - local[rows, f0]) / (f1 - f0).clamp(min=1)[:, None] * two
    v_last = (local[rows, l0] - local[rows, l1]) / (l0 - l1).clamp(min=1)[:, None] * two
    return torch.cat([torch.nan_to_num(v_first), torch.nan_to_num(v_last),
                      local[rows, f0] / SCALE, local[rows, l0] / SCALE], dim=-1)


def _rotate(xy: Tensor, rot: Tensor, inverse: bool = False) -> Tensor:
    """Rotate points ``xy`` [A, T, 2] by the per-row angle given as (cos, sin) ``rot`` [A, 2]
    (by minus the angle when ``inverse``)."""
    c, s = rot[:, None, 0], rot[:, None, 1]
    if inverse:
        s = -s
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack([c * x - s * y, s * x + c * y], dim=-1)
