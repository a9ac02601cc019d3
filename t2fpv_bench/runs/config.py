"""What defines a run: :class:`RunConfig`, and ``key=value`` plugin options."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from t2fpv_bench.errors import BenchError
from t2fpv_bench.raw import FOLDS
from t2fpv_bench.seeds import check_seed
from t2fpv_bench.training.profiles import Profile, resolve_profile

#: Devices a run can train and test on.
DEVICES = ("cpu", "cuda")


class RunError(BenchError):
    """A run cannot start (bad fold, bad option, conflicting run directory, ...)."""


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run.  Plugin names are registry names or ``pkg.mod:Class``;
    ``*_options`` are the plugins' constructor keyword arguments (recorded in the result).
    The config is never modified by :func:`~t2fpv_bench.runs.execute`.  Bad values (device,
    threads, workers, a seed outside ``0 .. 2**63 - 1``, an lr that is not a finite number
    above 0) raise :class:`RunError` here, before anything is written."""

    imputer: str
    predictor: str
    corrector: str | None = None
    imputer_options: Mapping[str, Any] = field(default_factory=dict)
    corrector_options: Mapping[str, Any] = field(default_factory=dict)
    predictor_options: Mapping[str, Any] = field(default_factory=dict)
    profile: str | Profile = "paper"  # a name of PROFILES or a Profile
    folds: Sequence[str] = FOLDS
    seed: int = 1
    dataset: Path | None = None
    raw: Path | None = None
    out: Path | None = None
    workers: int = 1
    threads: int = 1
    lr: float | None = None
    device: str = "cpu"
    progress: bool = True
    #: A weights file or a directory of ``<fold>.pt`` (:mod:`t2fpv_bench.weights`): the torch
    #: plugins are loaded from it and only tested (implies ``eval_only``).
    weights: Path | None = None
    #: Train nothing: test the plugins as built (or as loaded from ``weights``).
    eval_only: bool = False

    def __post_init__(self) -> None:
        for name in ("imputer_options", "corrector_options", "predictor_options"):
            object.__setattr__(self, name, dict(getattr(self, name)))  # a copy, not an alias
        object.__setattr__(self, "folds", tuple(self.folds))
        if self.device not in DEVICES:
            raise RunError(f"unknown device {self.device!r}: expected one of "
                           f"{', '.join(DEVICES)}")
        if int(self.threads) < 1 or int(self.workers) < 1:
            raise RunError("threads and workers must be at least 1")
        try:
            check_seed(self.seed)
        except BenchError as exc:
            raise RunError(str(exc)) from None
        lr = self.lr
        if lr is not None and (isinstance(lr, bool) or not isinstance(lr, (int, float))
                               or not math.isfinite(lr) or lr <= 0):
            raise RunError(f"--lr {lr}: expected a finite number above 0 (or no --lr: the "
                           "predictor's reference learning rate)")
        resolve_profile(self.profile)  # an unknown name fails here, before any work

    def options(self, kind: str) -> dict[str, Any]:
        """The constructor options of the ``kind`` plugin (a copy)."""
        return dict(getattr(self, f"{kind}_options"))


def parse_options(pairs: Sequence[str] | None, flag: str) -> dict[str, Any]:
    """``["k=v", ...]`` -> ``{k: v}``; a value is read as JSON when it parses (numbers, true,
    false, null, lists), else kept as a string.  ``flag`` names the option in errors."""
    out: dict[str, Any] = {}
    for pair in pairs or ():
        key, sep, text = pair.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise RunError(f"{flag} {pair!r}: expected key=value with key a Python identifier")
        if key in out:
            raise RunError(f"{flag} {key} given twice")
        try:
            out[key] = json.loads(text)
        except ValueError:
            out[key] = text
    return out
