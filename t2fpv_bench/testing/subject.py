"""How the conformance kit calls a plugin (as the harness does) and compares its outputs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from t2fpv_bench.api import KIND_BASES, KINDS, Plugin
from t2fpv_bench.arrays import is_tensor as _is_tensor
from t2fpv_bench.arrays import is_torch_module_class as _is_module_class
from t2fpv_bench.arrays import to_numpy as _np
from t2fpv_bench.batch import GT_FIELDS, GroundTruthUnavailable, SceneBatch, scene_rows
from t2fpv_bench.constants import OBS_LEN, PRED_LEN
from t2fpv_bench.testing.batches import filled_history

#: Tolerance for values a plugin promises to keep (float32 round trips).
KEEP_ATOL = 1e-5
#: Tolerance for outputs that must agree across batch layouts (float32 arithmetic).
LAYOUT_ATOL = 1e-4
#: Samples drawn, and z-score allowed, when comparing stochastic predictors across layouts.
LAYOUT_SAMPLES = 128
LAYOUT_Z = 6.0
#: Predicted first step further than this from the last observed point (median over agents)
#: means the predictor does not return absolute world positions.
ABSOLUTE_RADIUS_M = 5.0


class ConformanceError(AssertionError):
    """A plugin failed a conformance check; ``check`` names it, the message says why."""

    def __init__(self, check: str, message: str) -> None:
        super().__init__(f"{check}: {message}")
        self.check = check
        self.detail = message



class _Subject:
    """A plugin instance plus the conversions and call conventions the harness applies."""

    def __init__(self, plugin: Any) -> None:
        self.plugin = plugin
        self.torch = _is_module(plugin)

    @classmethod
    def factory(cls, obj_or_cls: Any) -> Callable[[], _Subject]:
        if not isinstance(obj_or_cls, type):
            subject = cls(obj_or_cls)
            return lambda: subject

        def make() -> _Subject:
            if _is_module_class(obj_or_cls):
                import torch

                with torch.random.fork_rng():
                    torch.manual_seed(0)
                    return cls(obj_or_cls())
            return cls(obj_or_cls())

        return make

    def batch(self, batch: SceneBatch) -> SceneBatch:
        return batch.to_torch() if self.torch else batch.to_numpy()

    def array(self, x: np.ndarray) -> Any:
        if self.torch:
            import torch

            return torch.as_tensor(np.array(x, dtype=np.float32))
        return np.array(x, dtype=np.float32)

    def call(self, method: str, *args: Any, **kwargs: Any) -> Any:
        fn = getattr(self.plugin, method)
        if not self.torch:
            return fn(*args, **kwargs)
        import torch

        was_training = self.plugin.training
        self.plugin.eval()
        try:
            with torch.no_grad():
                return fn(*args, **kwargs)
        finally:
            self.plugin.train(was_training)

    def run(self, kind: str, batch: SceneBatch, *, k: int = 20, seed: int = 0) -> Any:
        """The plugin's output for a numpy batch, inputs converted as the harness does."""
        b = self.batch(batch)
        if kind == "imputer":
            return self.call("postprocess", self.call("impute", b))
        history = self.array(filled_history(batch.to_numpy()))
        if kind == "corrector":
            return self.call("correct", b, history)
        return self.call("predict", b, history, k=k, seed=seed)



_BATCH_FIELDS = ("obs", "valid", "heading", "is_ego", "scene_start")


class _GroundTruthProbe(SceneBatch):
    """A SceneBatch that records every attempt to read a ground-truth field."""

    reads: ClassVar[list[str]] = []

    def __getattr__(self, name: str) -> Any:
        if name in GT_FIELDS or name.startswith("gt"):
            type(self).reads.append(name)
        return super().__getattr__(name)


def _probe_class() -> type[_GroundTruthProbe]:
    # a fresh subclass per check, so that the record is per check; it keeps the public name
    return type("SceneBatch", (_GroundTruthProbe,), {"reads": [], "__module__": __name__})


def _needs_gt_message(exc: GroundTruthUnavailable) -> str:
    field = str(exc).split(" ", 1)[0]
    return (
        f"the plugin read batch.{field} at inference, where the batch holds no ground truth; "
        "it must work from the observed history alone"
    )


@dataclass(frozen=True)
class Check:
    """One conformance check bound to one plugin; call it to run it."""

    name: str
    kind: str
    plugin: str
    func: Callable[[], None]
    #: Why the plugin is known to fail this check (its ``expected_failed_checks``), or None.
    expected_failure: str | None = None

    @property
    def id(self) -> str:
        """A pytest-friendly id, ``<plugin>-<check>``."""
        return f"{self.plugin}-{self.name}"

    def __call__(self) -> None:
        try:
            self.func()
        except ConformanceError:
            raise
        except GroundTruthUnavailable as exc:
            raise ConformanceError(self.name, _needs_gt_message(exc)) from exc
        except Exception as exc:  # noqa: BLE001 - any crash is a failed check
            raise ConformanceError(
                self.name, f"the plugin raised {type(exc).__name__}: {exc}"
            ) from exc

    def __repr__(self) -> str:
        return f"Check({self.id})"


def _bind(func: Callable[..., None], factory: Callable[[], _Subject], kind: str,
          name: str | None) -> Callable[[], None]:
    def run() -> None:
        func(factory(), kind, name)

    return run


def _declared(cls: type, attr: str) -> bool:
    """True when ``attr`` is set by the plugin's own classes, not inherited from the API bases."""
    bases = {Plugin, *KIND_BASES.values()}
    return any(attr in vars(c) for c in cls.__mro__ if c not in bases)


def _declared_kind(obj_or_cls: Any) -> str:
    cls = obj_or_cls if isinstance(obj_or_cls, type) else type(obj_or_cls)
    kind = getattr(cls, "kind", None)
    if kind in KINDS:
        return kind
    raise ConformanceError(
        "metadata", f"{cls.__qualname__} declares no plugin kind; expected a subclass of "
        "t2fpv_bench.api.Imputer, Corrector or Predictor"
    )


def _plugin_label(obj_or_cls: Any) -> str:
    cls = obj_or_cls if isinstance(obj_or_cls, type) else type(obj_or_cls)
    return str(getattr(cls, "name", "") or cls.__name__)



def _is_module(obj: Any) -> bool:
    return _is_module_class(type(obj))




def _snapshot(x: Any) -> np.ndarray:
    return np.array(_np(x), copy=True)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if np.issubdtype(a.dtype, np.floating):
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    with np.errstate(invalid="ignore"):
        d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    return float(np.nanmax(d)) if d.size and not np.isnan(d).all() else float("nan")


def _expected_shape(kind: str, agents: int, k: int | None) -> tuple[int, ...]:
    if kind == "predictor":
        return (agents, k or 20, PRED_LEN, 2)
    return (agents, OBS_LEN, 2)


def _expect_array(subject: _Subject, out: Any, check: str) -> None:
    if subject.torch:
        if not _is_tensor(out):
            raise ConformanceError(
                check, f"returned {type(out).__name__}; a torch.nn.Module plugin must return a "
                "torch tensor"
            )
    elif not isinstance(out, np.ndarray):
        raise ConformanceError(
            check, f"returned {type(out).__name__}; a numpy plugin must return a numpy array"
        )


def _output(subject: _Subject, kind: str, batch: SceneBatch, check: str, *, k: int = 20,
            seed: int = 0) -> np.ndarray:
    """The plugin's output as float64 numpy, after the shape check has passed for it."""
    out = subject.run(kind, batch, k=k, seed=seed)
    _expect_array(subject, out, check)
    expected = _expected_shape(kind, batch.num_agents, k)
    if tuple(out.shape) != expected:
        raise ConformanceError(check, f"output shape {tuple(out.shape)}, expected {expected}")
    return np.asarray(_np(out), dtype=np.float64)


def _expect_finite(out: np.ndarray, check: str) -> None:
    bad = ~np.isfinite(out)
    if bad.any():
        rows = np.unique(np.nonzero(bad)[0])
        raise ConformanceError(
            check, f"{int(bad.sum())} NaN/Inf values in the output (agent rows "
            f"{rows[:5].tolist()}{'...' if rows.size > 5 else ''}); expected every value finite"
        )


def _expect_kept(out: np.ndarray, batch: SceneBatch, mask: np.ndarray, check: str,
                 what: str) -> None:
    obs = _np(batch.obs).astype(np.float64)
    diff = np.abs(out - obs)[mask]
    worst = float(diff.max()) if diff.size else 0.0
    if not worst <= KEEP_ATOL:
        raise ConformanceError(
            check, f"{what} changed by up to {worst:.3g} m; the plugin declares it keeps them, "
            f"so they must be returned unchanged (tolerance {KEEP_ATOL:g})"
        )


def _expect_layout_independent(subject: _Subject, kind: str, batch: SceneBatch,
                               scenes: np.ndarray, check: str, what: str) -> None:
    """The outputs for ``batch.select_scenes(scenes)`` are the matching rows of the full one."""
    rows, _ = scene_rows(_np(batch.scene_start), scenes)
    part = batch.select_scenes(scenes)
    k = LAYOUT_SAMPLES if kind == "predictor" else 20
    full = _output(subject, kind, batch, check, k=k)[rows]
    sub = _output(subject, kind, part, check, k=k)
    tol = LAYOUT_ATOL * (1.0 + np.abs(full))
    if np.all(np.abs(full - sub) <= tol):
        return
    if kind != "predictor":
        raise ConformanceError(
            check, f"{what} changed the output by up to {_max_diff(full, sub):.3g}; expected "
            "each scene's output to depend on that scene only"
        )
    # stochastic predictor: each agent's sample mean must agree within the sampling error
    mean_diff = np.abs(full.mean(axis=1) - sub.mean(axis=1))
    se = np.sqrt((full.var(axis=1) + sub.var(axis=1)) / full.shape[1])
    bound = LAYOUT_Z * se + LAYOUT_ATOL * (1.0 + np.abs(full.mean(axis=1)))
    if np.any(mean_diff > bound):
        worst = float(mean_diff.max())
        raise ConformanceError(
            check, f"{what} moved an agent's mean prediction (over {full.shape[1]} samples) by "
            f"{worst:.3g} m, beyond the sampling error; expected each scene's predictions to "
            "depend on that scene only"
        )


def _config_equal(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if set(a) != set(b):
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(np.asarray(x), np.asarray(y)):
                return False
        elif x != y and not (x != x and y != y):  # NaN == NaN here
            return False
    return True
