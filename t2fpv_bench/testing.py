"""Conformance kit for plugins, in the spirit of scikit-learn's ``check_estimator``.

Use it from a plugin package's own tests::

    from t2fpv_bench.testing import check_predictor, parametrize_with_checks

    def test_my_predictor_conforms():
        check_predictor(MyPredictor)          # raises ConformanceError on the first failure

    @parametrize_with_checks([MyImputer, MyPredictor])
    def test_conformance(check):              # one pytest item per check
        check()

A class is instantiated with its default configuration (a ``torch.nn.Module`` under
``torch.manual_seed(0)``, untrained); an instance is used as it is.  Trainable plugins are
called in eval mode under ``torch.no_grad()`` with torch tensors (:meth:`SceneBatch.to_torch`),
other plugins with numpy arrays, exactly as the harness calls them.

Every check raises :class:`ConformanceError` (an ``AssertionError``) whose message starts with
the check's name and says what was expected.  The checks:

``metadata``            kind, name, version and a supported ``api_version`` are declared (the
                        last two by the plugin's class itself, not inherited)
``config_roundtrip``    ``type(p)(**p.get_config())`` has the same configuration
``no_ground_truth``     the plugin never asks an inference batch for ground truth, and its
                        output is the same when ground truth would be within reach
``output_shape``        [A, 8, 2] (imputer, corrector) or [A, K, 12, 2] (predictor, several K),
                        of the input's array type
``output_dtype``        a floating-point array
``output_finite``       no NaN or infinity (every missing point is filled)
``keeps_observed``      valid points unchanged, when the plugin declares ``keeps_observed``
``keeps_ego``           ego rows unchanged, when a corrector declares ``keeps_ego``
``absolute_positions``  predictor: the first predicted step starts near the last observed point
``no_input_mutation``   the batch and the history are left as they were
``deterministic``       the same input (and seed) gives the same output
``scene_permutation``   permuting the scenes of a batch permutes the output rows
``scene_independence``  a scene's output does not depend on the other scenes in its batch
``ego_only_scenes``     scenes that hold only their ego
``three_valid_points``  detection tracks with only 3 valid points (the dataset minimum)

Stochastic predictors cannot be exactly permutation-equivariant (the noise drawn for a row
moves with the row), so for them the two permutation checks compare each agent's sample mean
over many samples against the sample spread instead of the samples themselves.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from t2fpv_bench.api import (
    INFERENCE_METHODS,
    KIND_BASES,
    KINDS,
    SUPPORTED_API_VERSIONS,
    Plugin,
)
from t2fpv_bench.batch import (
    GT_FIELDS,
    OBS_LEN,
    PRED_LEN,
    GroundTruthUnavailable,
    SceneBatch,
    TrainingBatch,
    scene_rows,
)
from t2fpv_bench.interp import fill_linear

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


# ---------------------------------------------------------------------------------------------
# synthetic batches


def make_batch(
    num_scenes: int = 4,
    agents_per_scene: int | tuple[int, int] = 4,
    missing_rate: float = 0.3,
    seed: int = 0,
    *,
    training: bool = False,
    min_valid: int = 3,
    dt: float = 0.4,
    det_noise: float = 0.15,
) -> SceneBatch | TrainingBatch:
    """Return a synthetic batch of walking pedestrians shaped like the frozen dataset.

    Each scene has ``agents_per_scene`` agents (an int, or an inclusive ``(low, high)`` range
    drawn per scene); row 0 is the ego, with a complete, noise-free history.  Agents walk at
    about 1.3 m/s (some stand) with slowly turning headings, sampled every ``dt`` seconds,
    around scene centres 8-16 m from the origin.  Detection rows get Gaussian position noise
    (``det_noise`` m) and lose each observed point with probability ``missing_rate``, but keep
    at least ``min_valid`` points (``missing_rate=1`` leaves exactly ``min_valid``).  Arrays are
    float32 / bool / int64 as in the dataset; ``training=True`` returns a
    :class:`TrainingBatch` with the ground-truth history and future.
    """
    if num_scenes < 1:
        raise ValueError("num_scenes must be >= 1")
    if not 0.0 <= missing_rate <= 1.0:
        raise ValueError("missing_rate must lie in [0, 1]")
    if not 1 <= min_valid <= OBS_LEN:
        raise ValueError(f"min_valid must lie in [1, {OBS_LEN}]")
    rng = np.random.default_rng(seed)
    if isinstance(agents_per_scene, tuple):
        low, high = agents_per_scene
        sizes = rng.integers(low, high + 1, num_scenes)
    else:
        sizes = np.full(num_scenes, agents_per_scene)
    if sizes.min() < 1:
        raise ValueError("every scene needs at least its ego")
    scene_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    a = int(scene_start[-1])
    steps = OBS_LEN + PRED_LEN
    is_ego = np.zeros(a, dtype=bool)
    is_ego[scene_start[:-1]] = True
    scene_of = np.repeat(np.arange(num_scenes), sizes)

    centre = rng.uniform(8.0, 16.0, (num_scenes, 2))
    start = centre[scene_of] + rng.uniform(-5.0, 5.0, (a, 2))
    speed = np.clip(rng.normal(1.3, 0.25, a), 0.4, 2.2)
    speed = np.where(rng.random(a) < 0.1, rng.uniform(0.0, 0.1, a), speed)  # some stand
    turn = rng.normal(0.0, 0.06, a)[:, None] + rng.normal(0.0, 0.04, (a, steps))
    heading = rng.uniform(-np.pi, np.pi, a)[:, None] + np.cumsum(turn, axis=1)
    step = (speed * dt)[:, None, None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    pos = start[:, None, :] + np.cumsum(step, axis=1) - step[:, :1]
    gt_hist, gt_fut = pos[:, :OBS_LEN], pos[:, OBS_LEN:]

    noise = rng.normal(0.0, det_noise, (a, OBS_LEN, 2)) * (~is_ego)[:, None, None]
    valid = rng.random((a, OBS_LEN)) >= missing_rate
    keep = np.argsort(rng.random((a, OBS_LEN)), axis=1)[:, :min_valid]
    np.put_along_axis(valid, keep, True, axis=1)
    valid[is_ego] = True
    obs = np.where(valid[..., None], gt_hist + noise, np.nan)
    head_noise = rng.normal(0.0, 0.1, (a, OBS_LEN)) * ~is_ego[:, None]
    obs_heading = np.where(valid, heading[:, :OBS_LEN] + head_noise, np.nan)
    obs_heading = (obs_heading + np.pi) % (2 * np.pi) - np.pi

    fields = dict(
        obs=obs.astype(np.float32),
        valid=valid,
        heading=obs_heading.astype(np.float32),
        is_ego=is_ego,
        scene_start=scene_start,
    )
    if training:
        return TrainingBatch(
            **fields, gt_hist=gt_hist.astype(np.float32), gt_fut=gt_fut.astype(np.float32)
        )
    return SceneBatch(**fields)


def filled_history(batch: SceneBatch) -> np.ndarray:
    """Return the linearly filled history [A, 8, 2] float32 of a numpy batch (corrector input)."""
    return fill_linear(_np(batch.obs), _np(batch.valid)).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# checks as objects


@dataclass(frozen=True)
class Check:
    """One conformance check bound to one plugin; call it to run it."""

    name: str
    kind: str
    plugin: str
    func: Callable[[], None]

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


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check."""

    name: str
    passed: bool
    message: str = ""


def iter_checks(
    obj_or_cls: Any, kind: str | None = None, name: str | None = None
) -> Iterator[Check]:
    """Yield the conformance checks of one plugin (class or instance), in order.

    ``kind`` defaults to the plugin's declared kind; ``name`` is the name it is registered
    under (the ``metadata`` check then requires the plugin's own ``name`` to match).
    """
    kind = kind or _declared_kind(obj_or_cls)
    label = name or _plugin_label(obj_or_cls)
    subject = _Subject.factory(obj_or_cls)
    for check_name, func in _CHECKS[kind]:
        yield Check(check_name, kind, label, _bind(func, subject, kind, name))


def run_checks(
    obj_or_cls: Any, kind: str | None = None, name: str | None = None
) -> list[CheckResult]:
    """Run every check of one plugin; return the results (failures do not stop the run)."""
    results = []
    for check in iter_checks(obj_or_cls, kind, name):
        try:
            check()
        except ConformanceError as exc:
            results.append(CheckResult(check.name, False, exc.detail))
        else:
            results.append(CheckResult(check.name, True))
    return results


def check_plugin(obj_or_cls: Any, kind: str | None = None) -> None:
    """Run every check of a plugin of any kind; raise :class:`ConformanceError` on the first."""
    for check in iter_checks(obj_or_cls, kind):
        check()


def check_imputer(obj_or_cls: Any) -> None:
    """Run every imputer check; raise :class:`ConformanceError` on the first failure."""
    check_plugin(obj_or_cls, "imputer")


def check_corrector(obj_or_cls: Any) -> None:
    """Run every corrector check; raise :class:`ConformanceError` on the first failure."""
    check_plugin(obj_or_cls, "corrector")


def check_predictor(obj_or_cls: Any) -> None:
    """Run every predictor check; raise :class:`ConformanceError` on the first failure."""
    check_plugin(obj_or_cls, "predictor")


def parametrize_with_checks(plugins: Iterable[Any]) -> Any:
    """A ``pytest.mark.parametrize("check", ...)`` over every check of every plugin given."""
    import pytest

    checks = [c for p in plugins for c in iter_checks(p)]
    return pytest.mark.parametrize("check", checks, ids=[c.id for c in checks])


# ---------------------------------------------------------------------------------------------
# calling a plugin the way the harness does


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


# ---------------------------------------------------------------------------------------------
# the checks


def _check_metadata(subject: _Subject, kind: str, name: str | None) -> None:
    cls = type(subject.plugin)
    check = "metadata"
    declared = getattr(cls, "kind", None)
    if declared != kind:
        raise ConformanceError(
            check, f"kind is {declared!r}, expected {kind!r} (subclass "
            f"t2fpv_bench.api.{KIND_BASES[kind].__name__})"
        )
    own = getattr(cls, "name", None)
    if not isinstance(own, str) or not own:
        raise ConformanceError(check, "the class must set `name`, a non-empty string")
    if name is not None and ":" not in name and own != name:
        raise ConformanceError(
            check, f"the class declares name {own!r} but is registered as {name!r}"
        )
    version = getattr(cls, "version", None)
    if not isinstance(version, str) or not version or not _declared(cls, "version"):
        raise ConformanceError(check, "the class must set `version`, its own version string")
    api = getattr(cls, "api_version", None)
    if not _declared(cls, "api_version"):
        raise ConformanceError(
            check, "the class must declare `api_version` itself (e.g. `api_version = 1`), the "
            f"plugin API it was written against; it inherits {api!r} from t2fpv_bench.api"
        )
    if api not in SUPPORTED_API_VERSIONS:
        raise ConformanceError(
            check, f"api_version is {api!r}, expected one of {sorted(SUPPORTED_API_VERSIONS)}"
        )
    method = INFERENCE_METHODS[kind]
    if not callable(getattr(subject.plugin, method, None)):
        raise ConformanceError(check, f"a {kind} must implement {method}()")
    if subject.torch and not callable(getattr(subject.plugin, "loss", None)):
        raise ConformanceError(check, "a trainable (torch.nn.Module) plugin must implement loss()")


def _check_config_roundtrip(subject: _Subject, kind: str, name: str | None) -> None:
    check = "config_roundtrip"
    config = subject.plugin.get_config()
    if not isinstance(config, dict):
        raise ConformanceError(check, f"get_config() returned {type(config).__name__}, not dict")
    params = inspect.signature(type(subject.plugin).__init__).parameters
    unknown = sorted(set(config) - set(params))
    if unknown and not any(p.kind == p.VAR_KEYWORD for p in params.values()):
        raise ConformanceError(
            check, f"get_config() returned {unknown}, which are not constructor arguments"
        )
    clone = type(subject.plugin)(**config).get_config()
    if not _config_equal(clone, config):
        raise ConformanceError(
            check, f"type(p)(**p.get_config()).get_config() is {clone!r}, expected {config!r}"
        )


def _check_no_ground_truth(subject: _Subject, kind: str, name: str | None) -> None:
    check = "no_ground_truth"
    training = make_batch(5, (1, 5), 0.35, seed=11, training=True)
    probe_cls = _probe_class()
    probe = probe_cls(**{f: getattr(training, f) for f in _BATCH_FIELDS})
    try:
        plain = _np(subject.run(kind, probe))
    except GroundTruthUnavailable as exc:
        raise ConformanceError(check, _needs_gt_message(exc)) from exc
    if probe_cls.reads:
        raise ConformanceError(
            check, f"the plugin tried to read {sorted(set(probe_cls.reads))} from its inference "
            "batch; a plugin must not look for ground truth"
        )
    again = _np(subject.run(kind, probe.to_numpy()))
    if not _same(plain, again):
        return  # not deterministic: the comparison below would prove nothing (see deterministic)
    leaky = _np(subject.run(kind, training))
    if plain.shape != leaky.shape or not np.allclose(plain, leaky, rtol=0, atol=LAYOUT_ATOL,
                                                     equal_nan=True):
        raise ConformanceError(
            check, "the output changed when the batch carried ground truth (a TrainingBatch); "
            "expected the same output as from the SceneBatch, since inference must not use it"
        )


def _check_output_shape(subject: _Subject, kind: str, name: str | None) -> None:
    batch = make_batch(5, (1, 5), 0.35, seed=1)
    for k in (20, 3) if kind == "predictor" else (None,):
        out = subject.run(kind, batch, k=k or 20)
        _expect_array(subject, out, "output_shape")
        expected = _expected_shape(kind, batch.num_agents, k)
        if tuple(out.shape) != expected:
            raise ConformanceError(
                "output_shape", f"output shape {tuple(out.shape)}, expected {expected}"
                + (f" for k={k}" if k else "")
            )


def _check_output_dtype(subject: _Subject, kind: str, name: str | None) -> None:
    out = subject.run(kind, make_batch(5, (1, 5), 0.35, seed=2))
    _expect_array(subject, out, "output_dtype")
    floating = out.is_floating_point() if subject.torch else np.issubdtype(out.dtype, np.floating)
    if not floating:
        raise ConformanceError("output_dtype", f"output dtype {out.dtype}, expected a float type")


def _check_output_finite(subject: _Subject, kind: str, name: str | None) -> None:
    out = _output(subject, kind, make_batch(6, (1, 6), 0.5, seed=3), "output_finite")
    _expect_finite(out, "output_finite")


def _check_keeps_observed(subject: _Subject, kind: str, name: str | None) -> None:
    if not getattr(subject.plugin, "keeps_observed", False):
        return
    batch = make_batch(5, (1, 5), 0.35, seed=4)
    out = _output(subject, kind, batch, "keeps_observed")
    _expect_kept(out, batch, _np(batch.valid), "keeps_observed", "valid (observed) points")


def _check_keeps_ego(subject: _Subject, kind: str, name: str | None) -> None:
    if not getattr(subject.plugin, "keeps_ego", False):
        return
    batch = make_batch(5, (1, 5), 0.35, seed=5)
    out = _output(subject, kind, batch, "keeps_ego")
    ego = np.broadcast_to(_np(batch.is_ego)[:, None], (batch.num_agents, OBS_LEN))
    _expect_kept(out, batch, ego, "keeps_ego", "ego rows")


def _check_absolute_positions(subject: _Subject, kind: str, name: str | None) -> None:
    batch = make_batch(6, (1, 5), 0.3, seed=6)
    out = _output(subject, kind, batch, "absolute_positions")
    last = filled_history(batch)[:, -1]
    dist = np.linalg.norm(out[:, :, 0] - last[:, None], axis=-1)
    median = float(np.median(dist))
    if not median <= ABSOLUTE_RADIUS_M:
        raise ConformanceError(
            "absolute_positions", f"the first predicted step is a median {median:.1f} m from the "
            f"last observed point, expected <= {ABSOLUTE_RADIUS_M:g} m: predictions must be "
            "absolute world positions, not displacements"
        )


def _check_no_input_mutation(subject: _Subject, kind: str, name: str | None) -> None:
    check = "no_input_mutation"
    batch = subject.batch(make_batch(5, (1, 5), 0.35, seed=7))
    before = {f: _snapshot(getattr(batch, f)) for f in _BATCH_FIELDS}
    history = subject.array(filled_history(batch.to_numpy()))
    history_before = _snapshot(history)
    if kind == "imputer":
        out = subject.call("impute", batch)
        out_before = _snapshot(out)
        subject.call("postprocess", out)
        if not _same(out_before, _snapshot(out)):
            raise ConformanceError(check, "postprocess(history) modified its input history")
    elif kind == "corrector":
        subject.call("correct", batch, history)
    else:
        subject.call("predict", batch, history, k=4, seed=0)
    for f, value in before.items():
        if not _same(value, _snapshot(getattr(batch, f))):
            raise ConformanceError(check, f"the plugin modified batch.{f} in place")
    if kind != "imputer" and not _same(history_before, _snapshot(history)):
        raise ConformanceError(check, "the plugin modified the history it was given in place")


def _check_deterministic(subject: _Subject, kind: str, name: str | None) -> None:
    batch = make_batch(5, (1, 5), 0.35, seed=8)
    first = _output(subject, kind, batch, "deterministic", seed=3)
    second = _output(subject, kind, batch, "deterministic", seed=3)
    if not _same(first, second):
        what = "the same seed gave different samples" if kind == "predictor" else (
            "two calls on the same batch gave different outputs")
        raise ConformanceError(
            "deterministic", f"{what} (max difference {_max_diff(first, second):.3g}); "
            "expected identical outputs"
        )


def _check_scene_permutation(subject: _Subject, kind: str, name: str | None) -> None:
    batch = make_batch(6, (1, 5), 0.35, seed=9)
    order = np.array([3, 0, 5, 1, 4, 2])
    _expect_layout_independent(subject, kind, batch, order, "scene_permutation",
                               "permuting the scenes of the batch")


def _check_scene_independence(subject: _Subject, kind: str, name: str | None) -> None:
    batch = make_batch(6, (1, 5), 0.35, seed=10)
    _expect_layout_independent(subject, kind, batch, np.array([4, 1]), "scene_independence",
                               "predicting scenes 4 and 1 on their own")


def _check_ego_only_scenes(subject: _Subject, kind: str, name: str | None) -> None:
    check = "ego_only_scenes"
    batch = make_batch(3, 1, 0.3, seed=12)
    out = _output(subject, kind, batch, check)
    _expect_finite(out, check)
    if kind != "predictor" and getattr(subject.plugin, "keeps_observed", False):
        _expect_kept(out, batch, _np(batch.valid), check, "ego histories (all observed)")


def _check_three_valid_points(subject: _Subject, kind: str, name: str | None) -> None:
    check = "three_valid_points"
    batch = make_batch(4, 4, 1.0, seed=13, min_valid=3)
    out = _output(subject, kind, batch, check)
    _expect_finite(out, check)
    if kind != "predictor" and getattr(subject.plugin, "keeps_observed", False):
        _expect_kept(out, batch, _np(batch.valid), check, "the 3 valid points of each track")


_COMMON_HEAD = [
    ("metadata", _check_metadata),
    ("config_roundtrip", _check_config_roundtrip),
    ("no_ground_truth", _check_no_ground_truth),
    ("output_shape", _check_output_shape),
    ("output_dtype", _check_output_dtype),
    ("output_finite", _check_output_finite),
]
_COMMON_TAIL = [
    ("no_input_mutation", _check_no_input_mutation),
    ("deterministic", _check_deterministic),
    ("scene_permutation", _check_scene_permutation),
    ("scene_independence", _check_scene_independence),
    ("ego_only_scenes", _check_ego_only_scenes),
    ("three_valid_points", _check_three_valid_points),
]
_CHECKS: dict[str, list[tuple[str, Callable[..., None]]]] = {
    "imputer": _COMMON_HEAD + [("keeps_observed", _check_keeps_observed)] + _COMMON_TAIL,
    "corrector": _COMMON_HEAD
    + [("keeps_observed", _check_keeps_observed), ("keeps_ego", _check_keeps_ego)]
    + _COMMON_TAIL,
    "predictor": _COMMON_HEAD + [("absolute_positions", _check_absolute_positions)]
    + _COMMON_TAIL,
}

#: The names of the checks run on each plugin kind, in order.
CHECK_NAMES: dict[str, tuple[str, ...]] = {k: tuple(n for n, _ in v) for k, v in _CHECKS.items()}


# ---------------------------------------------------------------------------------------------
# helpers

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


def _is_module_class(cls: type) -> bool:
    try:
        import torch
    except ImportError:  # pragma: no cover
        return False
    return issubclass(cls, torch.nn.Module)


def _is_module(obj: Any) -> bool:
    return _is_module_class(type(obj))


def _is_tensor(x: Any) -> bool:
    return type(x).__module__.startswith("torch") and hasattr(x, "detach")


def _np(x: Any) -> np.ndarray:
    if _is_tensor(x):
        return x.detach().cpu().numpy()
    return np.asarray(x)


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
