"""The harness-owned training loop: one stage of epochs with validation-based model selection.

A stage trains a set of torch modules on the summed losses that a step function returns for a
batch of scene numbers.  After every epoch it scores the validation split (lower is better),
keeps the best epoch's weights, and writes a checkpoint (weights, optimiser, RNG states, epoch,
best so far) atomically, so a killed run resumes at the next epoch with identical numbers.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from t2fpv_bench.api import LR_DECAYS, OPTIMIZERS, Plugin, TrainingSpec
from t2fpv_bench.errors import BenchError
from t2fpv_bench.progress import show_progress
from t2fpv_bench.training.checkpoint import (
    CHECKPOINT_VERSION,
    CheckpointError,
    capture_rng,
    clone_state,
    load_checkpoint,
    restore_rng,
    save_atomic,
)


class TrainingFailed(BenchError):
    """A plugin raised or produced non-finite values during training or evaluation."""


class PluginFailure(Exception):
    """Raised inside a step or validation function: ``who`` names the plugin."""

    def __init__(self, who: str, detail: str) -> None:
        super().__init__(f"{who} {detail}" if who else detail)
        self.who = who
        self.detail = detail




@dataclass(frozen=True)
class StageSettings:
    """Optimiser and budget of one training stage (all recorded in the result).

    ``lr_schedule`` holds ``(epoch, factor)`` steps already mapped onto this stage's ``epochs``
    (see :meth:`from_spec`); ``select_from`` is the first epoch eligible for model selection;
    ``selection`` the validation score it selects by (:data:`t2fpv_bench.api.SELECTIONS`).
    ``warmup_steps`` optimiser steps ramp the rate linearly up to ``lr`` (0: none), after which
    ``lr_decay`` (:data:`t2fpv_bench.api.LR_DECAYS`) shapes it.
    """

    epochs: int
    lr: float
    weight_decay: float = 0.01
    grad_clip_norm: float | None = 10.0
    batch_scenes: int = 32
    max_train_batches: int | None = None
    optimizer: str = "AdamW"
    lr_schedule: tuple[tuple[int, float], ...] = ()
    select_from: int = 1
    momentum: float = 0.0
    selection: str = "val_min_ade"
    lr_decay: str = "step"
    warmup_steps: int = 0

    def __post_init__(self) -> None:
        if self.lr_decay not in LR_DECAYS:
            raise BenchError(f"unknown lr decay {self.lr_decay!r}: expected one of "
                             f"{', '.join(LR_DECAYS)}")
        if int(self.epochs) < 1 or int(self.warmup_steps) < 0 or not self.lr > 0:
            raise BenchError(f"stage settings need epochs >= 1, lr > 0 and warmup_steps >= 0, "
                             f"got epochs={self.epochs}, lr={self.lr}, "
                             f"warmup_steps={self.warmup_steps}")

    @classmethod
    def from_spec(cls, spec: TrainingSpec, epochs: int | None = None,
                  max_train_batches: int | None = None, lr: float | None = None,
                  batch_scenes: int | None = None) -> StageSettings:
        """Settings of a stage that trains by ``spec`` for ``epochs`` epochs (default: the
        spec's own budget), its schedule scaled to that budget; ``lr`` overrides the rate,
        ``batch_scenes`` the spec's batch size."""
        n = int(spec.epochs if epochs is None else epochs)
        return cls(
            epochs=n, lr=float(spec.lr if lr is None else lr),
            weight_decay=float(spec.weight_decay), grad_clip_norm=spec.grad_clip,
            batch_scenes=int(spec.batch_scenes if batch_scenes is None else batch_scenes),
            max_train_batches=max_train_batches, optimizer=spec.optimizer,
            lr_schedule=tuple((spec.scale_epoch(e, n), f) for e, f in spec.lr_schedule),
            select_from=min(n, spec.scale_epoch(spec.select_from, n)),
            momentum=float(spec.momentum), selection=spec.selection,
        )

    def lr_factor(self, epoch: int) -> float:
        """Learning-rate factor of 1-based ``epoch`` (the last schedule step reached)."""
        factor = 1.0
        for start, f in self.lr_schedule:
            if epoch >= start:
                factor = f
        return factor

    def lr_at(self, step: int, epoch: int, total_steps: int) -> float:
        """Learning rate of 0-based optimiser ``step``, taken in 1-based ``epoch`` of a stage
        of ``total_steps`` steps."""
        if self.lr_decay == "cosine":
            span = max(int(total_steps) - self.warmup_steps, 1)
            t = min(max(step - self.warmup_steps, 0) / span, 1.0)
            factor = 0.5 * (1.0 + math.cos(math.pi * t))
        else:
            factor = self.lr_factor(epoch)
        if step < self.warmup_steps:
            factor *= (step + 1) / self.warmup_steps
        return self.lr * factor

    def to_dict(self) -> dict[str, Any]:
        """Return the settings as a JSON-ready dict."""
        out = asdict(self)
        out["lr_schedule"] = [list(step) for step in self.lr_schedule]
        return out


@dataclass
class StageResult:
    """Outcome of a stage: the selected epoch (1-based), its weights and the epoch log."""

    best_epoch: int
    best_score: float
    best_state: dict[str, dict[str, torch.Tensor]]
    epoch_log: list[dict[str, Any]]
    train_time_s: float


StepFn = Callable[[np.ndarray], Mapping[str, torch.Tensor]]
ValFn = Callable[[], float]


def epoch_order(num_scenes: int, seed: int, epoch: int) -> np.ndarray:
    """The seeded shuffle of scene numbers for ``epoch`` (0-based)."""
    return np.random.default_rng([int(seed), int(epoch)]).permutation(num_scenes)


def epoch_batches(order: np.ndarray, batch_scenes: int, cap: int | None) -> list[np.ndarray]:
    """Split a scene order into batches of ``batch_scenes``, keeping at most ``cap`` of them."""
    batches = [order[i : i + batch_scenes] for i in range(0, len(order), batch_scenes)]
    return batches if cap is None else batches[:cap]


def _make_optimizer(params: list[torch.nn.Parameter], s: StageSettings) -> torch.optim.Optimizer:
    if s.optimizer == "AdamW":
        return torch.optim.AdamW(params, lr=s.lr, weight_decay=s.weight_decay)
    if s.optimizer == "Adam":
        return torch.optim.Adam(params, lr=s.lr, weight_decay=s.weight_decay)
    if s.optimizer == "SGD":
        return torch.optim.SGD(params, lr=s.lr, momentum=s.momentum,
                               weight_decay=s.weight_decay)
    raise BenchError(f"unknown optimizer {s.optimizer!r}: expected one of {', '.join(OPTIMIZERS)}")


def train_stage(
    modules: Mapping[str, torch.nn.Module],
    num_scenes: int,
    step_fn: StepFn,
    val_fn: ValFn,
    settings: StageSettings,
    seed: int,
    checkpoint: Path,
    fingerprint: str,
    where: str,
    progress: bool = True,
) -> StageResult:
    """Train ``modules`` (label -> module, labels name the plugins in messages).

    ``step_fn(scenes)`` returns label -> scalar loss for a batch of scene numbers; the stage
    minimises their sum.  ``val_fn()`` returns the validation score (lower is better).
    ``where`` ("fold eth" ...) goes into error messages.  Resumes from ``checkpoint`` when it
    exists and carries the same ``fingerprint``.
    """
    params = [p for m in modules.values() for p in m.parameters() if p.requires_grad]
    if not params:
        raise BenchError(f"{where}: nothing to train (no parameters with requires_grad)")
    opt = _make_optimizer(params, settings)
    start, best_epoch, best_score, best_state, log, spent = 0, 0, math.inf, {}, [], 0.0
    if checkpoint.exists():
        ck = load_checkpoint(checkpoint)
        if ck.get("fingerprint") != fingerprint:
            raise CheckpointError(
                f"{checkpoint}: checkpoint belongs to a different configuration; "
                "remove it (or use another --out) to start again"
            )
        for label, module in modules.items():
            module.load_state_dict(ck["modules"][label])
        opt.load_state_dict(ck["optimizer"])
        restore_rng(ck["rng"])
        start, best_epoch, best_score = ck["epoch"], ck["best_epoch"], ck["best_score"]
        best_state, log, spent = ck["best_state"], list(ck["epoch_log"]), ck["train_time_s"]

    per_epoch = len(epoch_batches(np.arange(num_scenes), settings.batch_scenes,
                                  settings.max_train_batches))
    total_steps = settings.epochs * per_epoch
    steps = sum(int(e["batches"]) for e in log)
    bar = _progress(total_steps, start * per_epoch, where, progress)
    try:
        for epoch in range(start, settings.epochs):
            t0 = time.perf_counter()
            for m in modules.values():
                m.train()
                if isinstance(m, Plugin):  # e.g. a teacher-forcing schedule
                    m.on_epoch_start(epoch + 1, settings.epochs)
            bar.set_description(f"{where} epoch {epoch + 1}/{settings.epochs}")
            order = epoch_order(num_scenes, seed, epoch)
            total, count, parts = 0.0, 0, {}
            first_lr = None
            for scenes in epoch_batches(order, settings.batch_scenes,
                                        settings.max_train_batches):
                lr = settings.lr_at(steps, epoch + 1, total_steps)
                first_lr = lr if first_lr is None else first_lr
                for group in opt.param_groups:
                    group["lr"] = lr
                steps += 1
                losses = _step(modules, step_fn, scenes, params, opt, settings, where, epoch)
                for who, value in losses.items():
                    parts[who] = parts.get(who, 0.0) + value
                loss = sum(losses.values())
                total += loss
                count += 1
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
            try:
                score = float(val_fn())
            except PluginFailure as exc:
                raise TrainingFailed(f"{exc} ({where}, epoch {epoch + 1}, validation)") from None
            if not math.isfinite(score):
                raise TrainingFailed(
                    f"validation score is {score} ({where}, epoch {epoch + 1})"
                )
            if epoch + 1 >= settings.select_from and score < best_score:
                best_epoch, best_score = epoch + 1, score
                best_state = {label: clone_state(m) for label, m in modules.items()}
            spent += time.perf_counter() - t0
            log.append({"epoch": epoch + 1, "train_loss": total / max(count, 1),
                        "train_losses": {k: v / max(count, 1) for k, v in parts.items()},
                        "batches": count, "steps": steps, "lr": first_lr,
                        "val_score": score,
                        "time_s": time.perf_counter() - t0})
            bar.set_postfix(loss=f"{total / max(count, 1):.4f}", val=f"{score:.4f}")
            save_atomic(
                {
                    "version": CHECKPOINT_VERSION,
                    "fingerprint": fingerprint,
                    "epoch": epoch + 1,
                    "modules": {label: m.state_dict() for label, m in modules.items()},
                    "optimizer": opt.state_dict(),
                    "rng": capture_rng(),
                    "best_epoch": best_epoch,
                    "best_score": best_score,
                    "best_state": best_state,
                    "epoch_log": log,
                    "train_time_s": spent,
                },
                checkpoint,
            )
    finally:
        bar.close()
    return StageResult(best_epoch, best_score, best_state, log, spent)


def _step(
    modules: Mapping[str, torch.nn.Module],
    step_fn: StepFn,
    scenes: np.ndarray,
    params: list[torch.nn.Parameter],
    opt: torch.optim.Optimizer,
    settings: StageSettings,
    where: str,
    epoch: int,
) -> dict[str, float]:
    at = f"{where}, epoch {epoch + 1}"
    try:
        losses = step_fn(scenes)
    except PluginFailure as exc:
        raise TrainingFailed(f"{exc} ({at})") from None
    total = None
    values = {}
    for who, loss in losses.items():
        if not isinstance(loss, torch.Tensor) or loss.numel() != 1:
            raise TrainingFailed(f"{who} loss is not a scalar tensor ({at})")
        value = float(loss.detach())
        if not math.isfinite(value):
            raise TrainingFailed(f"{who} returned a non-finite loss ({value}) ({at})")
        values[who] = value
        total = loss if total is None else total + loss
    if total is None:
        raise TrainingFailed(f"no plugin returned a loss ({at})")
    opt.zero_grad(set_to_none=True)
    total.backward()
    clip = math.inf if settings.grad_clip_norm is None else settings.grad_clip_norm
    norm = torch.nn.utils.clip_grad_norm_(params, clip)
    if not torch.isfinite(norm):
        bad = [
            label
            for label, m in modules.items()
            if any(p.grad is not None and not torch.isfinite(p.grad).all()
                   for p in m.parameters())
        ]
        raise TrainingFailed(f"non-finite gradient in {', '.join(bad) or 'a plugin'} ({at})")
    opt.step()
    return values


def _progress(total: int, initial: int, where: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=where, unit="batch", file=sys.stderr,
                disable=not show_progress(enabled), dynamic_ncols=True, leave=False)
