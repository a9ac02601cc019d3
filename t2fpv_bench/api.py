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
  owns the optimiser, the epochs, model selection and checkpoints.
* Inference methods get a :class:`~t2fpv_bench.batch.SceneBatch`, which holds no ground truth.
* Inputs are never modified in place; outputs are new arrays of the documented shape, finite.
"""

from __future__ import annotations

import inspect
from typing import Any, ClassVar

from t2fpv_bench.batch import SceneBatch, TrainingBatch

#: The plugin API version this harness implements.
API_VERSION = 1
#: Plugin API versions this harness can load.
SUPPORTED_API_VERSIONS = frozenset({1})

#: The three plugin kinds, in pipeline order.
KINDS = ("imputer", "corrector", "predictor")


class Plugin:
    """Common base of all plugins."""

    kind: ClassVar[str] = ""
    name: ClassVar[str] = ""
    version: ClassVar[str] = "0"
    api_version: ClassVar[int] = API_VERSION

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
