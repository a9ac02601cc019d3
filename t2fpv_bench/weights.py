"""Weights files: trained torch plugins, saved so that they can be scored without retraining.

A weights file (``.pt``, written with ``torch.save``, read with ``torch.load(weights_only=True)``
so that no pickled object is ever executed) is one dict:

=================  ==========================================================================
key                value
=================  ==========================================================================
``format``         ``"t2fpv-bench-weights"``
``format_version`` ``1``
``fold``           the leave-one-out fold whose train split trained it (``eth`` ... ``zara2``)
``dataset_hash``   content hash of the dataset it was trained on (None: trained elsewhere)
``source``         free provenance (plain values: run name, seed, best epoch, paper, ...)
``plugins``        kind -> ``{"name", "version", "origin", "config", "state"}``: the plugin's
                   registered name and version, its ``get_config()`` and its ``state_dict()``
=================  ==========================================================================

``t2fpv-bench run`` writes one per fold (``weights/<fold>.pt``, every trained plugin at its
selected epoch); :func:`save_weights` writes one for a model trained outside the harness.
``t2fpv-bench predict --weights`` and ``run --weights`` score them.  A file is scored on its own
fold only: the other folds' test scenes are in its fold's train split.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from t2fpv_bench.api import KINDS
from t2fpv_bench.atomic import atomic_path
from t2fpv_bench.errors import BenchError
from t2fpv_bench.jsonio import plain
from t2fpv_bench.raw import FOLDS, sha256_file

#: ``format`` of a weights file.
WEIGHTS_FORMAT = "t2fpv-bench-weights"
#: ``format_version`` written now (and the only one read).
WEIGHTS_VERSION = 1


class WeightsError(BenchError):
    """A weights file is missing, unreadable, or does not fit the plugins it is loaded into."""


@dataclass(frozen=True)
class Weights:
    """A validated weights file: trained plugin states of one fold."""

    path: Path
    sha256: str
    fold: str
    dataset_hash: str | None
    source: dict[str, Any]
    plugins: dict[str, dict[str, Any]] = field(repr=False)

    def describe(self) -> dict[str, Any]:
        """JSON-ready summary (file name, sha256, fold, dataset, source, per kind name, version
        and configuration), for records and predictions files."""
        return {"file": self.path.name, "sha256": self.sha256, "fold": self.fold,
                "dataset_hash": self.dataset_hash, "source": self.source,
                "plugins": {kind: {k: v for k, v in entry.items() if k != "state"}
                            for kind, entry in self.plugins.items()}}

    def config(self, kind: str) -> dict[str, Any] | None:
        """The configuration the ``kind`` plugin was saved with (None: no such plugin)."""
        entry = self.plugins.get(kind)
        return None if entry is None else dict(entry["config"])

    def check_kinds(self, modules: Mapping[str, Any]) -> None:
        """Refuse a file whose plugins are not exactly the trainable ones of ``modules``
        (kind -> plugin instance or None): each needs its weights, and weights of a plugin the
        combination lacks (a corrector the predictor was trained after) are not dropped."""
        from t2fpv_bench.arrays import has_trainable_parameters

        for kind in KINDS:
            obj = modules.get(kind)
            if has_trainable_parameters(obj) and kind not in self.plugins:
                raise WeightsError(
                    f"{self.path}: holds no {kind} weights, but {kind} "
                    f"{_name(obj)!r} is trainable (the file has {_listing(self.plugins)})")
            if kind in self.plugins and obj is None:
                raise WeightsError(
                    f"{self.path}: holds weights of {kind} {self.plugins[kind]['name']!r}, but "
                    f"the combination has no {kind} (pass the {kind} it was trained with)")
            if kind in self.plugins and self.plugins[kind]["name"] != _name(obj):
                raise WeightsError(
                    f"{self.path}: holds weights of {kind} {self.plugins[kind]['name']!r}, not "
                    f"of {_name(obj)!r}")

    def load_into(self, kind: str, module: Any) -> None:
        """Load the ``kind`` state into ``module`` after checking that it is the same plugin
        (registered name) and that every tensor name and shape fits."""
        entry = self.plugins.get(kind)
        if entry is None:
            raise WeightsError(f"{self.path}: holds no {kind} weights "
                               f"(it has {_listing(self.plugins)})")
        if entry["name"] != _name(module):
            raise WeightsError(f"{self.path}: holds weights of {kind} {entry['name']!r}, not "
                               f"of {_name(module)!r}")
        state, own = entry["state"], module.state_dict()
        missing = sorted(set(own) - set(state))
        extra = sorted(set(state) - set(own))
        wrong = sorted(k for k in set(own) & set(state)
                       if tuple(own[k].shape) != tuple(state[k].shape))
        if missing or extra or wrong:
            parts = [f"{label} {_few(keys)}" for label, keys in
                     (("missing", missing), ("unexpected", extra), ("other shape", wrong))
                     if keys]
            what = "; ".join(parts)
            raise WeightsError(f"{self.path}: the {kind} {entry['name']!r} state does not fit "
                               f"the plugin as configured ({what}); expected the state_dict "
                               "of the same plugin and configuration")
        module.load_state_dict(state)


def save_weights(path: str | os.PathLike[str], modules: Mapping[str, Any], fold: str,
                 dataset_hash: str | None = None,
                 source: Mapping[str, Any] | None = None) -> Path:
    """Write the weights file of trained plugins (kind -> torch plugin instance; None entries
    are skipped) trained on ``fold``'s train split, atomically; return its path."""
    import torch

    if fold not in FOLDS:
        raise WeightsError(f"unknown fold {fold!r}: expected one of {', '.join(FOLDS)}")
    entries: dict[str, Any] = {}
    for kind, module in modules.items():
        if module is None:
            continue
        if kind not in KINDS:
            raise WeightsError(f"unknown plugin kind {kind!r}: expected one of "
                               f"{', '.join(KINDS)}")
        cls = type(module)
        entries[kind] = {
            "name": _name(module), "version": str(getattr(cls, "version", "")),
            "origin": f"{cls.__module__}:{cls.__qualname__}",
            "config": plain(module.get_config()),
            "state": {k: v.detach().cpu().clone() for k, v in module.state_dict().items()},
        }
    if not entries:
        raise WeightsError("no plugin to save: expected at least one trained torch plugin")
    obj = {"format": WEIGHTS_FORMAT, "format_version": WEIGHTS_VERSION, "fold": fold,
           "dataset_hash": dataset_hash, "source": plain(dict(source or {})),
           "plugins": entries}
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        torch.save(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def read_weights(path: str | os.PathLike[str]) -> Weights:
    """Read and validate a weights file; one-line :class:`WeightsError` otherwise."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt, foreign or holding pickled objects
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise WeightsError(f"{path}: not a readable weights file ({type(exc).__name__}"
                           f"{': ' + reason[:160] if reason else ''}); expected a "
                           f"{WEIGHTS_FORMAT} file (t2fpv_bench.weights)") from None
    if not isinstance(obj, dict) or obj.get("format") != WEIGHTS_FORMAT:
        raise WeightsError(f"{path}: not a {WEIGHTS_FORMAT} file (a bare state_dict or a "
                           "training checkpoint? write one with t2fpv_bench.weights.save_weights)")
    if obj.get("format_version") != WEIGHTS_VERSION:
        raise WeightsError(f"{path}: weights format_version {obj.get('format_version')!r}, "
                           f"expected {WEIGHTS_VERSION}")
    fold = obj.get("fold")
    if fold not in FOLDS:
        raise WeightsError(f"{path}: fold {fold!r}, expected one of {', '.join(FOLDS)}")
    plugins = obj.get("plugins")
    if not isinstance(plugins, dict) or not plugins or set(plugins) - set(KINDS):
        raise WeightsError(f"{path}: 'plugins' must map some of {', '.join(KINDS)} to their "
                           "weights")
    for kind, entry in plugins.items():
        if not (isinstance(entry, dict) and isinstance(entry.get("name"), str)
                and isinstance(entry.get("config"), dict)
                and isinstance(entry.get("state"), dict)
                and all(isinstance(v, torch.Tensor) for v in entry["state"].values())):
            raise WeightsError(f"{path}: the {kind} entry needs 'name' (str), 'config' (dict) "
                               "and 'state' (a state_dict of tensors)")
    source = obj.get("source")
    return Weights(path=path, sha256=sha256_file(path), fold=fold,
                   dataset_hash=obj.get("dataset_hash"),
                   source=dict(source) if isinstance(source, dict) else {},
                   plugins={k: dict(v) for k, v in plugins.items()})


def weights_by_fold(path: str | os.PathLike[str],
                    folds: list[str] | None) -> dict[str, Weights]:
    """The weights to score each fold with: ``path`` is one file (scored on its own fold only)
    or a directory of ``<fold>.pt`` files (``run``'s ``weights/``).  ``folds`` None means the
    file's fold, or every fold the directory holds."""
    path = Path(path)
    if path.is_dir():
        chosen = list(folds) if folds else [f for f in FOLDS if (path / f"{f}.pt").is_file()]
        if not chosen:
            raise WeightsError(f"{path}: holds no <fold>.pt weights file (folds: "
                               f"{', '.join(FOLDS)})")
        missing = [f for f in chosen if not (path / f"{f}.pt").is_file()]
        if missing:
            raise WeightsError(f"{path}: no weights for fold {', '.join(missing)} (expected "
                               f"{', '.join(f'{f}.pt' for f in missing)})")
        out = {f: read_weights(path / f"{f}.pt") for f in chosen}
    else:
        w = read_weights(path)
        out = {f: w for f in (folds or [w.fold])}
    for fold, w in out.items():
        if w.fold != fold:
            raise WeightsError(
                f"{w.path}: trained on fold {w.fold}, so it cannot be scored on fold {fold} "
                f"(fold {fold}'s test scenes are in fold {w.fold}'s train split); pass "
                "--folds " + w.fold + " or a directory of <fold>.pt files")
    return out


def _name(obj: Any) -> str:
    cls = type(obj)
    return str(getattr(cls, "name", "") or cls.__name__)


def _listing(plugins: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} {v['name']!r}" for k, v in plugins.items()) or "none"


def _few(keys: list[str]) -> str:
    return ", ".join(keys[:3]) + (f" (+{len(keys) - 3})" if len(keys) > 3 else "")
