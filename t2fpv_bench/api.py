"""Plugin API, version 1.

Three kinds of plugin, each a class:

* :class:`Imputer` fills the missing points of every observed history.
* :class:`Corrector` refines an imputed history (CoFE is one).
* :class:`Predictor` samples K future trajectories per agent.

Contract (in the spirit of scikit-learn estimators):

* Constructor keyword arguments are the plugin's whole configuration; ``get_config()`` returns
  them.  Every class sets ``name``, ``version`` (its own) and ``api_version``: the plugin API
  version it was written against, as a literal (``api_version = 1``), so that a later harness
  can tell an old plugin from a current one.  The defaults below exist so that code imports;
  the conformance kit (:mod:`t2fpv_bench.testing`) requires a plugin class to declare
  ``version`` and ``api_version`` itself.  See ``docs/plugins.md``.
* A plugin that needs no training implements only its inference method and works on numpy
  arrays.
* A trainable plugin also subclasses :class:`torch.nn.Module`, receives torch tensors, and
  implements ``loss(batch, history)`` on a :class:`~t2fpv_bench.batch.TrainingBatch`; the harness
  owns the optimiser, the epochs, model selection and checkpoints.  The plugin declares how it
  is trained in one class attribute, ``training_spec = TrainingSpec(...)`` (optimiser, learning rate
  and its step schedule, weight decay, epochs, gradient clip, first epoch eligible for model
  selection), and may react to the schedule in :meth:`Plugin.on_epoch_start`.
* Inference methods get a :class:`~t2fpv_bench.batch.SceneBatch`, which holds no ground truth.
* Inputs are never modified in place; outputs are new arrays of the documented shape, finite.
"""

from __future__ import annotations

import inspect
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

from t2fpv_bench.batch import SceneBatch, TrainingBatch

#: The plugin API version this harness implements.
API_VERSION = 1
#: Plugin API versions this harness can load.
SUPPORTED_API_VERSIONS = frozenset({1})

#: The three plugin kinds, in pipeline order.
KINDS = ("imputer", "corrector", "predictor")


#: Optimisers the harness's training loop can build for :class:`TrainingSpec`.
OPTIMIZERS = ("AdamW", "Adam", "SGD")
#: Validation scores a :class:`TrainingSpec` can select its best epoch by (lower is better):
#: the validation minADE (K = 20, the inference pipeline) or the validation loss (the summed
#: ``loss()`` of the trained plugins on the validation scenes, in eval mode, without gradients).
SELECTIONS = ("val_min_ade", "val_loss")
#: How a profile may shape the learning rate within a stage: ``step`` (the ``lr_schedule``
#: factors, per epoch: the reference behaviour) or ``cosine`` (half a cosine from the peak rate
#: after the warm-up towards 0 at the end of the stage: step s of T after W warm-up steps gets
#: 0.5 (1 + cos(pi (s - W) / (T - W)))).
LR_DECAYS = ("step", "cosine")


@dataclass(frozen=True)
class TrainingSpec:
    """How the harness trains a trainable plugin: its reference schedule.

    ``optimizer`` is one of :data:`OPTIMIZERS`; ``lr`` the initial learning rate;
    ``lr_schedule`` a tuple of ``(epoch, factor)`` steps: from the start of 1-based ``epoch``
    on, the learning rate is ``lr * factor`` (the last step reached wins; ``()`` is a constant
    rate); ``grad_clip`` the gradient-norm clip (None: no clipping); ``select_from`` the first
    epoch whose validation score may be selected as the best (e.g. once teacher forcing is off).
    ``momentum`` is SGD's momentum (must stay 0 for the Adam family); ``batch_scenes`` the
    training batch size in whole scenes; ``selection`` the validation score the best epoch is
    chosen by, one of :data:`SELECTIONS`.

    Epoch numbers refer to the reference budget of ``epochs`` epochs.  A profile that trains for
    fewer epochs scales them with :meth:`scale_epoch`, so a shortened run keeps the shape of the
    schedule.  Every field is recorded in the run's result record.
    """

    optimizer: str = "AdamW"
    lr: float = 1e-4
    weight_decay: float = 0.01
    epochs: int = 100
    grad_clip: float | None = 10.0
    lr_schedule: tuple[tuple[int, float], ...] = ()
    select_from: int = 1
    momentum: float = 0.0
    batch_scenes: int = 32
    selection: str = "val_min_ade"

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"TrainingSpec.optimizer is {self.optimizer!r}: expected one of "
                             f"{', '.join(OPTIMIZERS)}")
        if not (self.lr > 0 and self.weight_decay >= 0 and int(self.epochs) >= 1):
            raise ValueError(f"TrainingSpec needs lr > 0, weight_decay >= 0 and epochs >= 1, "
                             f"got lr={self.lr}, weight_decay={self.weight_decay}, "
                             f"epochs={self.epochs}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ValueError(f"TrainingSpec.grad_clip is {self.grad_clip}: expected > 0 or None")
        steps = tuple((int(e), float(f)) for e, f in self.lr_schedule)
        if any(e < 1 or f <= 0 for e, f in steps) or list(steps) != sorted(steps):
            raise ValueError(f"TrainingSpec.lr_schedule is {self.lr_schedule!r}: expected "
                             "(epoch >= 1, factor > 0) pairs in increasing epoch order")
        object.__setattr__(self, "lr_schedule", steps)
        if int(self.select_from) < 1:
            raise ValueError(f"TrainingSpec.select_from is {self.select_from}: expected >= 1")
        if not 0 <= self.momentum < 1 or (self.momentum and self.optimizer != "SGD"):
            raise ValueError(f"TrainingSpec.momentum is {self.momentum}: expected 0 <= momentum "
                             "< 1, and 0 unless the optimizer is SGD")
        if int(self.batch_scenes) < 1:
            raise ValueError(f"TrainingSpec.batch_scenes is {self.batch_scenes}: expected >= 1")
        if self.selection not in SELECTIONS:
            raise ValueError(f"TrainingSpec.selection is {self.selection!r}: expected one of "
                             f"{', '.join(SELECTIONS)}")

    def scale_epoch(self, epoch: int, epochs: int) -> int:
        """Reference epoch ``epoch`` (1-based) mapped onto a budget of ``epochs`` epochs."""
        if int(epochs) == int(self.epochs):
            return int(epoch)
        scaled = round((int(epoch) - 1) * int(epochs) / int(self.epochs)) + 1
        return min(int(epochs), max(1, scaled))

    def lr_at(self, epoch: int, epochs: int | None = None) -> float:
        """Learning rate of 1-based ``epoch`` in a run of ``epochs`` epochs (default: the
        reference budget)."""
        epochs = self.epochs if epochs is None else epochs
        factor = 1.0
        for start, f in self.lr_schedule:
            if epoch >= self.scale_epoch(start, epochs):
                factor = f
        return self.lr * factor

    def to_dict(self) -> dict[str, Any]:
        """Return the spec as a JSON-ready dict."""
        out = asdict(self)
        out["lr_schedule"] = [list(step) for step in self.lr_schedule]
        return out


class Plugin:
    """Common base of all plugins."""

    kind: ClassVar[str] = ""
    name: ClassVar[str] = ""
    version: ClassVar[str] = "0"
    api_version: ClassVar[int] = API_VERSION
    #: How the harness trains this plugin (trainable plugins only).
    training_spec: ClassVar[TrainingSpec] = TrainingSpec()
    #: Conformance checks this plugin is known to fail: check name -> reason.  The kit reports
    #: them as expected failures instead of errors (scikit-learn's ``expected_failed_checks``).
    expected_failed_checks: ClassVar[dict[str, str]] = {}

    def on_epoch_start(self, epoch: int, epochs: int) -> None:
        """Called by the harness before every training epoch (1-based ``epoch`` of ``epochs``);
        a schedule such as teacher forcing reads it.  Does nothing by default."""

    def get_config(self) -> dict[str, Any]:
        """Return the constructor arguments this plugin was built with."""
        sig = inspect.signature(type(self).__init__)
        out: dict[str, Any] = {}
        for pname, param in sig.parameters.items():
            if pname == "self" or param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
                continue
            out[pname] = getattr(self, pname, param.default)
        return out

    @classmethod
    def is_trainable(cls) -> bool:
        """True when the plugin is a ``torch.nn.Module`` trained by the harness."""
        try:
            import torch
        except ImportError:  # pragma: no cover
            return False
        return issubclass(cls, torch.nn.Module)


class Imputer(Plugin):
    """Fills missing history points.

    ``impute(batch)`` returns the complete history [A, 8, 2] (same array type as
    ``batch.obs``).  When ``keeps_observed`` is True, the valid points of the imputer's output
    (``postprocess(impute(batch))``) are the observed ones, unchanged.

    ``postprocess(history)`` runs after the corrector (or right after ``impute`` when there is
    none); the default returns the history unchanged.  The reference's smoothing imputer uses it:
    imputer -> CoFE -> smoothing -> predictor.  The imputer's full output is therefore
    ``postprocess(impute(batch))``.
    """

    kind: ClassVar[str] = "imputer"
    keeps_observed: ClassVar[bool] = True
    #: Trainable imputers run in their own stage before the predictor (Adam, no decay).
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(optimizer="Adam", lr=1e-3,
                                                    weight_decay=0.0, epochs=50)

    def impute(self, batch: SceneBatch) -> Any:  # pragma: no cover - interface
        """Return the imputed history [A, 8, 2]."""
        raise NotImplementedError

    def postprocess(self, history: Any) -> Any:
        """Return the history after correction; identity unless overridden."""
        return history

    def loss(self, batch: TrainingBatch) -> Any:  # pragma: no cover - interface
        """Trainable imputers: the training loss of a batch (a scalar tensor)."""
        raise NotImplementedError


class Corrector(Plugin):
    """Refines an imputed history.

    ``correct(batch, history)`` returns the corrected history [A, 8, 2].  Trainable correctors
    implement ``loss(batch, history)`` returning ``(loss, corrected_history)`` so the harness
    can pass the corrected history on to the predictor.

    ``keeps_observed``: when True, valid (tracked) points are returned unchanged and only the
    missing ones are replaced (CoFE does this).  ``keeps_ego``: when True, the ego rows are
    returned unchanged.  Both are promises the conformance kit checks; declare only what holds.
    """

    kind: ClassVar[str] = "corrector"
    keeps_observed: ClassVar[bool] = False
    keeps_ego: ClassVar[bool] = False

    def correct(self, batch: SceneBatch, history: Any) -> Any:  # pragma: no cover
        """Return the corrected history [A, 8, 2]."""
        raise NotImplementedError

    def loss(self, batch: TrainingBatch, history: Any) -> tuple[Any, Any]:  # pragma: no cover
        """Trainable correctors: ``(loss, corrected_history)`` for a training batch."""
        raise NotImplementedError


class Predictor(Plugin):
    """Samples future trajectories.

    ``predict(batch, history, k, seed)`` returns [A, k, 12, 2] absolute world positions for the
    12 future steps, given the complete (imputed) history [A, 8, 2].  The same seed gives the
    same samples.
    """

    kind: ClassVar[str] = "predictor"

    def predict(
        self, batch: SceneBatch, history: Any, k: int = 20, seed: int = 0
    ) -> Any:  # pragma: no cover - interface
        """Return K sampled futures [A, k, 12, 2]."""
        raise NotImplementedError

    def loss(self, batch: TrainingBatch, history: Any) -> Any:  # pragma: no cover
        """Trainable predictors: the training loss of a batch (a scalar tensor)."""
        raise NotImplementedError


#: The base class of every plugin kind.
KIND_BASES: dict[str, type[Plugin]] = {
    "imputer": Imputer,
    "corrector": Corrector,
    "predictor": Predictor,
}

#: The inference method every plugin kind implements.
INFERENCE_METHODS: dict[str, str] = {
    "imputer": "impute",
    "corrector": "correct",
    "predictor": "predict",
}


def plugin_label(obj_or_cls: Any, qualified: bool = False) -> str:
    """``kind 'name'`` of a plugin (class or instance), for messages; ``qualified`` adds the
    class's import path."""
    cls = obj_or_cls if isinstance(obj_or_cls, type) else type(obj_or_cls)
    kind = getattr(cls, "kind", "") or "plugin"
    name = getattr(cls, "name", "") or cls.__name__
    if qualified:
        return f"{kind} {name!r} ({cls.__module__}.{cls.__qualname__})"
    return f"{kind} '{name}'"
