"""Inference pipeline: imputer -> [corrector] -> imputer.postprocess -> predictor.

The order is the reference's: the imputer fills the missing history points, the corrector (CoFE)
refines the imputed history, the imputer's ``postprocess`` hook runs next (the ``smooth`` imputer
smooths there, after CoFE), and the predictor samples K futures.

Work is done in chunks of ``batch_scenes`` whole scenes, in scene order.  Chunk ``i`` gets the
predictor seed :func:`chunk_seed` ``(seed, i)``, so results are the same on every run for the same
``seed`` and ``batch_scenes`` (changing ``batch_scenes`` changes the chunks and hence the samples
of a stochastic predictor).  Plugins only ever receive a :class:`~t2fpv_bench.batch.SceneBatch`
(no ground truth).  A ``torch.nn.Module`` plugin receives torch tensors (float32, on the device of
its parameters) and runs in eval mode under ``torch.inference_mode()`` (no autograd and no
version counting; what it returns is converted to numpy), with torch's global RNG seeded by
the chunk seed inside ``torch.random.fork_rng`` (the caller's RNG state is left alone); any other
plugin receives numpy arrays (float64 histories).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
from tqdm import tqdm

from t2fpv_bench.api import Corrector, Imputer, Predictor, plugin_label
from t2fpv_bench.arrays import is_torch_module
from t2fpv_bench.batch import OBS_LEN, PRED_LEN, SceneBatch
from t2fpv_bench.errors import PluginError
from t2fpv_bench.progress import show_progress


def chunk_seed(seed: int, chunk_index: int) -> int:
    """Return the predictor seed of chunk ``chunk_index`` for the run seed ``seed`` (31 bits)."""
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(chunk_index)]).generate_state(1)
    return int(state[0] & 0x7FFFFFFF)


def impute_history(
    data: Any,
    imputer: Imputer,
    corrector: Corrector | None = None,
    batch_scenes: int = 256,
    progress: bool = False,
    postprocess: bool = True,
) -> np.ndarray:
    """Return the final history [A, 8, 2] float64: ``postprocess(correct(impute(batch)))``.

    ``data`` is a ``SplitData`` (anything with ``scene_batch()``) or a
    :class:`~t2fpv_bench.batch.SceneBatch` (a ``TrainingBatch`` is reduced to its inference view).
    ``postprocess=False`` stops before the imputer's post-processing (the harness does that when
    a corrector is trained between imputation and post-processing).
    """
    batch = _scene_batch(data)
    out = np.empty((batch.num_agents, OBS_LEN, 2), dtype=np.float64)
    with _inference_mode(imputer, corrector):
        for _, (r0, r1), chunk in _chunks(batch, batch_scenes, progress, "impute"):
            out[r0:r1] = _history(chunk, imputer, corrector, postprocess)
    return out


def run_inference(
    data: Any,
    imputer: Imputer,
    predictor: Predictor,
    corrector: Corrector | None = None,
    k: int = 20,
    seed: int = 0,
    batch_scenes: int = 256,
    progress: bool = False,
    out: np.ndarray | None = None,
    history_out: np.ndarray | None = None,
) -> np.ndarray:
    """Return K sampled futures [A, k, 12, 2] float32 (world metres) for every agent of ``data``.

    ``data`` is a ``SplitData`` or a :class:`~t2fpv_bench.batch.SceneBatch`.  ``out``, when
    given, is a float32 [A, k, 12, 2] array to fill (and return) instead of a new one;
    ``history_out``, when given, an [A, 8, 2] array that receives the final history the
    predictor was given (what :func:`impute_history` returns).  A plugin
    that raises, or returns a wrong shape or NaN/Inf, gives a
    :class:`~t2fpv_bench.errors.PluginError` naming the plugin.
    """
    if int(k) < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    batch = _scene_batch(data)
    shape = (batch.num_agents, int(k), PRED_LEN, 2)
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    elif out.shape != shape or out.dtype != np.float32:
        raise ValueError(f"out must be float32 {shape}, got {out.dtype} {out.shape}")
    with _inference_mode(imputer, corrector, predictor):
        for index, (r0, r1), chunk in _chunks(batch, batch_scenes, progress, "predict"):
            history = _history(chunk, imputer, corrector)
            if history_out is not None:
                history_out[r0:r1] = history
            s = chunk_seed(seed, index)
            pred = _call(
                predictor,
                "predict",
                lambda b, h, s=s: predictor.predict(b, h, k=int(k), seed=s),
                chunk,
                history,
                seed=s,
            )
            out[r0:r1] = _checked(pred, (r1 - r0, int(k), PRED_LEN, 2), predictor, "predict")
    return out


# --------------------------------------------------------------------------- internals


def _history(chunk: SceneBatch, imputer: Imputer, corrector: Corrector | None,
             postprocess: bool = True) -> np.ndarray:
    a = chunk.num_agents
    shape = (a, OBS_LEN, 2)
    h = _call(imputer, "impute", lambda b, _h: imputer.impute(b), chunk, None)
    h = _checked(h, shape, imputer, "impute")
    if corrector is not None:
        h = _call(corrector, "correct", lambda b, hh: corrector.correct(b, hh), chunk, h)
        h = _checked(h, shape, corrector, "correct")
    if not postprocess:
        return h
    h = _call(imputer, "postprocess", lambda _b, hh: imputer.postprocess(hh), chunk, h)
    return _checked(h, shape, imputer, "postprocess")


def _scene_batch(data: Any) -> SceneBatch:
    if isinstance(data, SceneBatch):
        batch = data.inference()  # drops ground truth when given a TrainingBatch
    elif hasattr(data, "scene_batch"):
        batch = data.scene_batch()
    else:
        raise TypeError(f"expected a SplitData or SceneBatch, got {type(data).__name__}")
    return batch.to_numpy()


def _chunks(
    batch: SceneBatch, batch_scenes: int, progress: bool, desc: str
) -> Iterator[tuple[int, tuple[int, int], SceneBatch]]:
    if int(batch_scenes) < 1:
        raise ValueError(f"batch_scenes must be >= 1, got {batch_scenes}")
    start = np.asarray(batch.scene_start, dtype=np.int64)
    num_scenes = len(start) - 1
    bar = tqdm(
        total=num_scenes, unit="scene", desc=desc, file=sys.stderr,
        disable=not show_progress(progress)
    )
    try:
        for index, s0 in enumerate(range(0, num_scenes, int(batch_scenes))):
            s1 = min(s0 + int(batch_scenes), num_scenes)
            r0, r1 = int(start[s0]), int(start[s1])
            # copies: a plugin that writes into its inputs cannot corrupt the split's arrays
            chunk = SceneBatch(
                obs=batch.obs[r0:r1].copy(),
                valid=batch.valid[r0:r1].copy(),
                heading=batch.heading[r0:r1].copy(),
                is_ego=batch.is_ego[r0:r1].copy(),
                scene_start=start[s0 : s1 + 1] - r0,
            )
            yield index, (r0, r1), chunk
            bar.update(s1 - s0)
    finally:
        bar.close()


def _label(plugin: Any) -> str:
    return plugin_label(plugin, qualified=True)


def _device(module: Any) -> Any:
    for p in module.parameters():
        return p.device
    for b in module.buffers():
        return b.device
    return None


def _call(plugin: Any, method: str, fn: Any, chunk: SceneBatch, history: Any, seed: int = 0):
    """Call ``fn(batch, history)`` with inputs in the plugin's array type; wrap its errors."""
    if is_torch_module(plugin):
        import torch

        device = _device(plugin)
        batch_in = chunk.to_torch(device=device)
        hist_in = None
        if history is not None:
            hist_in = torch.as_tensor(history, dtype=torch.float32, device=device)
        cuda = [device] if device is not None and device.type == "cuda" else []
        with torch.random.fork_rng(devices=cuda):
            torch.manual_seed(seed)
            return _guarded(plugin, method, fn, batch_in, hist_in)
    hist_in = None if history is None else np.array(history, dtype=np.float64)
    return _guarded(plugin, method, fn, chunk, hist_in)


def _guarded(plugin: Any, method: str, fn: Any, batch: Any, history: Any) -> Any:
    try:
        return fn(batch, history)
    except PluginError:
        raise
    except Exception as exc:
        raise PluginError(
            f"{_label(plugin)} failed in {method}(): {type(exc).__name__}: {exc}"
        ) from exc


def _checked(value: Any, shape: tuple[int, ...], plugin: Any, method: str) -> np.ndarray:
    if type(value).__module__.startswith("torch"):
        value = value.detach().cpu().numpy()
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PluginError(
            f"{_label(plugin)} {method}() returned {type(value).__name__}, expected a float "
            f"array of shape {shape}"
        ) from exc
    if arr.shape != shape:
        raise PluginError(
            f"{_label(plugin)} {method}() returned shape {tuple(arr.shape)}, expected {shape}"
        )
    finite = np.isfinite(arr).reshape(shape[0], -1).all(axis=1) if shape[0] else np.ones(0, bool)
    if not finite.all():
        raise PluginError(
            f"{_label(plugin)} {method}() returned NaN or Inf for {int((~finite).sum())} of "
            f"{shape[0]} agents (first at row {int(np.argmin(finite))} of the chunk)"
        )
    return arr


@contextlib.contextmanager
def _inference_mode(*plugins: Any) -> Iterator[None]:
    """Eval mode and ``torch.inference_mode()`` for torch plugins; restores training flags
    after."""
    modules = [p for p in plugins if p is not None and is_torch_module(p)]
    if not modules:
        yield
        return
    import torch

    flags = [m.training for m in modules]
    try:
        for m in modules:
            m.eval()
        with torch.inference_mode():
            yield
    finally:
        for m, flag in zip(modules, flags, strict=True):
            m.train(flag)
