"""The conformance checks, one function each (``(subject, kind, name)``), and the list of
checks run on each plugin kind."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

from t2fpv_bench.api import INFERENCE_METHODS, KIND_BASES, SUPPORTED_API_VERSIONS, TrainingSpec
from t2fpv_bench.batch import GroundTruthUnavailable, scene_rows
from t2fpv_bench.constants import OBS_LEN
from t2fpv_bench.testing.batches import filled_history, make_batch, replace_scenes
from t2fpv_bench.testing.subject import (
    _BATCH_FIELDS,
    ABSOLUTE_RADIUS_M,
    LAYOUT_ATOL,
    Check,
    ConformanceError,
    _config_equal,
    _declared,
    _declared_kind,
    _expect_array,
    _expect_finite,
    _expect_kept,
    _expect_layout_independent,
    _expected_shape,
    _max_diff,
    _needs_gt_message,
    _np,
    _output,
    _probe_class,
    _same,
    _snapshot,
    _Subject,
)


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
    check = "scene_independence"
    batch = make_batch(6, (1, 5), 0.35, seed=10)
    keep = np.array([4, 1])
    # exact: the same layout and seed, only the other scenes' content changed
    rows, _ = scene_rows(_np(batch.scene_start), keep)
    other = replace_scenes(batch, keep, seed=110, missing_rate=0.35)
    mine = _output(subject, kind, batch, check)[rows]
    changed = _output(subject, kind, other, check)[rows]
    if not _same(mine, changed):
        raise ConformanceError(
            check, "changing the other scenes of the batch (same scene sizes, same seed) "
            f"changed the output of scenes 4 and 1 by up to {_max_diff(mine, changed):.3g}; "
            "expected identical output, since each scene's output must depend on that scene "
            "only (no batch statistics, no graph or pooling across scenes)"
        )
    _expect_layout_independent(subject, kind, batch, keep, check,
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
def _check_training_spec(subject: _Subject, kind: str, name: str | None) -> None:
    check = "training_spec"
    cls = type(subject.plugin)
    spec = getattr(cls, "training_spec", None)
    if not isinstance(spec, TrainingSpec):
        raise ConformanceError(check, f"training_spec is {type(spec).__name__}, expected a "
                               "t2fpv_bench.api.TrainingSpec")
    last = max([spec.select_from, *(e for e, _ in spec.lr_schedule)])
    if last > spec.epochs:
        raise ConformanceError(check, f"the schedule reaches epoch {last} of a "
                               f"{spec.epochs}-epoch budget; expected every epoch <= epochs")
    if not subject.torch:
        return
    import torch

    plugin = subject.plugin
    was_training = plugin.training
    plugin.train()
    try:
        for epoch, epochs in ((1, spec.epochs), (spec.epochs, spec.epochs), (1, 2), (2, 2)):
            plugin.on_epoch_start(epoch, epochs)
        batch = make_batch(4, (1, 4), 0.35, seed=11, training=True).to_torch()
        if kind == "imputer":
            out = plugin.loss(batch)
        else:
            history = torch.as_tensor(filled_history(batch.inference().to_numpy()),
                                      dtype=torch.float32)
            out = plugin.loss(batch, history)
            if kind == "corrector":
                if not (isinstance(out, tuple) and len(out) == 2):
                    raise ConformanceError(check, "loss(batch, history) returned "
                                           f"{type(out).__name__}, expected a (loss, "
                                           "corrected_history) tuple")
                out = out[0]
        if not (isinstance(out, torch.Tensor) and out.numel() == 1 and bool(out.isfinite())):
            raise ConformanceError(check, f"loss() returned {out!r}; expected a finite scalar "
                                   "tensor")
        params = [p for p in plugin.parameters() if p.requires_grad]
        if params:
            grads = torch.autograd.grad(out, params, allow_unused=True)
            if all(g is None or not bool(g.abs().sum() > 0) for g in grads):
                raise ConformanceError(check, "loss() gives no gradient to any parameter; "
                                       "expected the harness to be able to train the plugin")
    finally:
        plugin.train(was_training)


_CHECKS: dict[str, list[tuple[str, Callable[..., None]]]] = {
    "imputer": _COMMON_HEAD + [("keeps_observed", _check_keeps_observed)] + _COMMON_TAIL,
    "corrector": _COMMON_HEAD
    + [("keeps_observed", _check_keeps_observed), ("keeps_ego", _check_keeps_ego)]
    + _COMMON_TAIL,
    "predictor": _COMMON_HEAD + [("absolute_positions", _check_absolute_positions)]
    + _COMMON_TAIL,
}
for _kind in _CHECKS:
    _CHECKS[_kind].append(("training_spec", _check_training_spec))

#: The names of the checks run on each plugin kind, in order.
CHECK_NAMES: dict[str, tuple[str, ...]] = {k: tuple(n for n, _ in v) for k, v in _CHECKS.items()}


def _public(check_name: str, func: Callable[..., None]) -> Callable[..., None]:
    def check(plugin: Any, kind: str | None = None, name: str | None = None) -> None:
        kind = kind or _declared_kind(plugin)
        Check(check_name, kind, name or check_name,
              lambda: func(_Subject.factory(plugin)(), kind, name))()

    check.__name__ = check.__qualname__ = f"check_{check_name}"
    check.__doc__ = (f"Run the ``{check_name}`` conformance check on ``plugin`` (a class or an "
                     "instance); raise ConformanceError when it fails.")
    return check


#: The public single-check functions, ``check_<name>(plugin, kind=None, name=None)``.
__all__ = sorted({f"check_{n}" for names in CHECK_NAMES.values() for n in names})
for _name, _func in {n: f for v in _CHECKS.values() for n, f in v}.items():
    globals()[f"check_{_name}"] = _public(_name, _func)
