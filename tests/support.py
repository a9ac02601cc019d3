"""Tiny plugins and a tiny dataset for the runner tests (imported by test_runner*.py and by the
subprocesses those tests start, as ``tests.support:<Class>``).  Holds no tests itself."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from t2fpv_bench.api import Corrector, Imputer, Predictor, TrainingSpec
from t2fpv_bench.batch import GroundTruthUnavailable, SceneBatch, TrainingBatch
from t2fpv_bench.imputers.linear import linear_fill
from t2fpv_bench.raw import FOLDS, SPLITS

# ------------------------------------------------------------------------------ dataset

_LOCATION_FILE = {"eth": "biwi_eth", "hotel": "biwi_hotel", "univ": "students001",
                  "zara1": "crowds_zara01", "zara2": "crowds_zara02"}


def write_tiny_raw(root: Path, peds: int = 8, frames: int = 40, seed: int = 0) -> Path:
    """Write a tiny raw tree (one file per fold/split, smooth random walks)."""
    rng = np.random.default_rng(seed)
    for fi, fold in enumerate(FOLDS):
        for si, split in enumerate(SPLITS):
            d = root / fold / split
            d.mkdir(parents=True, exist_ok=True)
            rows = []
            for p in range(peds):
                start = rng.normal(size=2) * 3
                vel = rng.normal(size=2) * 0.4
                acc = rng.normal(size=2) * 0.02
                for t in range(frames):
                    xy = start + vel * t + acc * t * t
                    rows.append(f"{t * 10}\t{p + 1}\t{xy[0]:.3f}\t{xy[1]:.3f}")
            name = _LOCATION_FILE[FOLDS[(fi + si) % len(FOLDS)]]
            (d / f"{name}_{split}.txt").write_text("\n".join(rows) + "\n")
    return root


def build_tiny_dataset(tmp: Path, peds: int = 8, frames: int = 40) -> Path:
    """A tiny complete dataset: the ``bev`` build of a tiny raw tree, then every detection row
    loses a seeded selection of observed points (NaN, valid False; >= 3 kept), so imputers and
    correctors have work.  Manifest hashes are rewritten with the dataset package's helpers."""
    from t2fpv_bench.dataset.build import build_dataset
    from t2fpv_bench.dataset.format import MANIFEST, content_hash
    from t2fpv_bench.dataset.npzio import read_npz, write_npz
    from t2fpv_bench.raw import sha256_file

    raw = write_tiny_raw(tmp / "raw", peds=peds, frames=frames)
    out = build_dataset(raw, tmp / "dataset", source="bev", seed=0, progress=False)
    manifest = json.loads((out / MANIFEST).read_text())
    rng = np.random.default_rng(5)
    for rel in sorted(manifest["files"]):
        arrays = read_npz(out / rel)
        valid = arrays["valid"].copy()
        det = ~arrays["is_ego"]
        drop = (rng.random(valid.shape) < 0.35) & det[:, None]
        drop[:, [0, 4, 7]] = False  # keep >= 3 points per track
        valid &= ~drop
        obs = arrays["obs"].copy()
        obs[~valid] = np.nan
        heading = arrays["heading"].copy()
        heading[~valid] = np.nan
        arrays.update(valid=valid, obs=obs, heading=heading)
        write_npz(out / rel, arrays)
        manifest["files"][rel] = sha256_file(out / rel)
    manifest["content_hash"] = content_hash(manifest)
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return out


# ------------------------------------------------------------------------------ plugins


def _last_velocity(history: torch.Tensor) -> torch.Tensor:
    return history[:, -1] - history[:, -2]


class TinyPredictor(Predictor, torch.nn.Module):
    """Constant velocity, scaled per future step by learned gains, plus seeded noise."""

    name: ClassVar[str] = "tiny"
    version: ClassVar[str] = "1"
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(lr=0.05)

    def __init__(self, noise: float = 0.1) -> None:
        torch.nn.Module.__init__(self)
        self.noise = noise
        self.gain = torch.nn.Parameter(torch.rand(12) * 0.5 + 0.75)
        self.shift = torch.nn.Parameter(torch.zeros(12, 2))

    def _mean(self, history: torch.Tensor) -> torch.Tensor:
        steps = torch.arange(1, 13, dtype=history.dtype)
        vel = _last_velocity(history)
        return (history[:, -1, None] + vel[:, None] * (steps * self.gain)[None, :, None]
                + self.shift[None])

    def loss(self, batch: TrainingBatch, history: torch.Tensor) -> torch.Tensor:
        self._before_loss(batch)
        return (self._mean(history) - batch.gt_fut).norm(dim=-1).mean()

    def _before_loss(self, batch: TrainingBatch) -> None:
        """Hook for the instrumented subclasses."""

    def predict(self, batch: SceneBatch, history: torch.Tensor, k: int = 20,
                seed: int = 0) -> torch.Tensor:
        gen = torch.Generator().manual_seed(int(seed))
        mean = self._mean(history)
        noise = torch.randn((mean.shape[0], k, 12, 2), generator=gen) * self.noise
        return mean[:, None] + noise


class SlowPredictor(TinyPredictor):
    """TinyPredictor whose every loss call sleeps ``$T2FPV_TEST_SLEEP`` seconds and appends a
    line to ``$T2FPV_TEST_CALLS`` (when set), so a test can kill it mid-run and count calls."""

    name: ClassVar[str] = "slow"

    def _before_loss(self, batch: TrainingBatch) -> None:
        log = os.environ.get("T2FPV_TEST_CALLS")
        if log:
            with open(log, "a") as fh:
                fh.write("loss\n")
        time.sleep(float(os.environ.get("T2FPV_TEST_SLEEP", "0")))


class NaNPredictor(TinyPredictor):
    """TinyPredictor whose loss turns NaN from its ``fail_at``-th call on (counted per class)."""

    name: ClassVar[str] = "nanpred"
    calls: ClassVar[int] = 0
    fail_at: ClassVar[int] = 4

    def loss(self, batch: TrainingBatch, history: torch.Tensor) -> torch.Tensor:
        type(self).calls += 1
        out = super().loss(batch, history)
        return out * float("nan") if type(self).calls >= type(self).fail_at else out


class RaisingPredictor(TinyPredictor):
    """TinyPredictor whose predict() raises (at validation)."""

    name: ClassVar[str] = "raiser"

    def predict(self, batch: SceneBatch, history: torch.Tensor, k: int = 20,
                seed: int = 0) -> torch.Tensor:
        raise RuntimeError("boom in predict")


class LossRaisingPredictor(TinyPredictor):
    """TinyPredictor whose loss() raises."""

    name: ClassVar[str] = "lossraiser"

    def loss(self, batch: TrainingBatch, history: torch.Tensor) -> torch.Tensor:
        raise ValueError("bad shapes in loss")


class ScheduledPredictor(TinyPredictor):
    """TinyPredictor whose prediction shift is set per epoch by ``on_epoch_start`` (a buffer,
    so it is part of the saved state): validation is best at epoch 2 (0-based 1)."""

    name: ClassVar[str] = "scheduled"
    SHIFTS: ClassVar[tuple[float, ...]] = (3.0, 0.0, 1.5, 2.5)

    def __init__(self, noise: float = 0.1) -> None:
        super().__init__(noise)
        self.register_buffer("offset", torch.zeros(()))
        with torch.no_grad():
            self.gain.fill_(1.0)

    def on_epoch_start(self, epoch: int, epochs: int) -> None:
        self.offset.fill_(self.SHIFTS[(epoch - 1) % len(self.SHIFTS)])

    def _mean(self, history: torch.Tensor) -> torch.Tensor:
        steps = torch.arange(1, 13, dtype=history.dtype)
        vel = _last_velocity(history)
        return history[:, -1, None] + vel[:, None] * steps[None, :, None] + self.offset

    def loss(self, batch: TrainingBatch, history: torch.Tensor) -> torch.Tensor:
        return (self.shift ** 2).sum() + 0.0 * self.gain.sum()


class ConstantVelocity(Predictor):
    """Non-trainable numpy predictor: K copies of the constant-velocity future."""

    name: ClassVar[str] = "cvtest"
    version: ClassVar[str] = "1"

    def predict(self, batch: SceneBatch, history: np.ndarray, k: int = 20,
                seed: int = 0) -> np.ndarray:
        history = np.asarray(history)
        vel = history[:, -1] - history[:, -2]
        fut = history[:, -1, None] + vel[:, None] * np.arange(1, 13)[None, :, None]
        return np.repeat(fut[:, None], k, axis=1)


class TinyCorrector(Corrector, torch.nn.Module):
    """Adds a learned per-step offset to missing detection points; trained on GT history."""

    name: ClassVar[str] = "tinycorr"
    version: ClassVar[str] = "1"
    keeps_observed: ClassVar[bool] = True
    keeps_ego: ClassVar[bool] = True

    def __init__(self, mode: str = "faithful") -> None:
        torch.nn.Module.__init__(self)
        self.mode = mode
        self.offset = torch.nn.Parameter(torch.zeros(8, 2))

    def correct(self, batch: SceneBatch, history: torch.Tensor) -> torch.Tensor:
        mask = (~batch.valid & ~batch.is_ego[:, None]).to(history.dtype)[..., None]
        return history + mask * self.offset[None]

    def loss(self, batch: TrainingBatch, history: torch.Tensor) -> tuple[Any, Any]:
        out = self.correct(batch, history)
        loss = (out - batch.gt_hist).norm(dim=-1).mean()
        return loss, (out.detach() if self.mode == "faithful" else out)


class TinyTrainableImputer(Imputer, torch.nn.Module):
    """Linear fill plus a learned per-step offset on missing points (a trainable imputer)."""

    name: ClassVar[str] = "tinyimp"
    version: ClassVar[str] = "1"
    training_spec: ClassVar[TrainingSpec] = TrainingSpec(optimizer="Adam", lr=0.05,
                                                    weight_decay=0.0, epochs=3)
    loss_calls: ClassVar[int] = 0

    def __init__(self) -> None:
        torch.nn.Module.__init__(self)
        self.offset = torch.nn.Parameter(torch.zeros(8, 2))

    def impute(self, batch: SceneBatch) -> torch.Tensor:
        return self._fill(batch)

    def _fill(self, batch: SceneBatch) -> torch.Tensor:
        filled = linear_fill(batch)
        mask = (~batch.valid).to(filled.dtype)[..., None]
        return filled + mask * self.offset[None]

    def loss(self, batch: TrainingBatch) -> torch.Tensor:
        type(self).loss_calls += 1
        return (self._fill(batch) - batch.gt_hist).norm(dim=-1).mean()


# ------------------------------------------------------------------------------ spies

#: (plugin, method, batch class name, whether ground truth could be read)
SPY_LOG: list[tuple[str, str, str, bool]] = []


def _spy(who: str, method: str, batch: Any) -> None:
    try:
        batch.gt_fut  # noqa: B018 - the point is to try
        batch.gt_hist  # noqa: B018
        leaked = True
    except GroundTruthUnavailable:
        leaked = False
    except AttributeError:
        leaked = False
    SPY_LOG.append((who, method, type(batch).__name__, leaked))


class SpyImputer(TinyTrainableImputer):
    """Trainable imputer that logs what every call receives."""

    name: ClassVar[str] = "spyimp"

    def impute(self, batch: SceneBatch) -> torch.Tensor:
        _spy("imputer", "impute", batch)
        return super().impute(batch)

    def postprocess(self, history: Any) -> Any:
        return history

    def loss(self, batch: TrainingBatch) -> torch.Tensor:
        _spy("imputer", "loss", batch)
        return super().loss(batch)


class SpyCorrector(TinyCorrector):
    """Corrector that logs what every call receives."""

    name: ClassVar[str] = "spycorr"

    def correct(self, batch: SceneBatch, history: torch.Tensor) -> torch.Tensor:
        _spy("corrector", "correct", batch)
        return super().correct(batch, history)

    def loss(self, batch: TrainingBatch, history: torch.Tensor) -> tuple[Any, Any]:
        _spy("corrector", "loss", batch)
        out = TinyCorrector.correct(self, batch, history)
        return (out - batch.gt_hist).norm(dim=-1).mean(), out.detach()


class SpyPredictor(TinyPredictor):
    """Predictor that logs what every call receives."""

    name: ClassVar[str] = "spypred"

    def predict(self, batch: SceneBatch, history: torch.Tensor, k: int = 20,
                seed: int = 0) -> torch.Tensor:
        _spy("predictor", "predict", batch)
        return super().predict(batch, history, k, seed)

    def _before_loss(self, batch: TrainingBatch) -> None:
        _spy("predictor", "loss", batch)


# ------------------------------------------------------------------------------ forged files


def npy_bytes(arr: np.ndarray) -> bytes:
    """The bytes ``numpy.save`` writes for ``arr`` (a ``.npy`` member of an ``.npz``)."""
    import io

    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
    return buf.getvalue()


def forged_npy(descr: str, shape: tuple[int, ...], data: bytes, header_pad: int = 0) -> bytes:
    """A ``.npy`` whose header declares ``descr`` and ``shape`` whatever ``data`` holds
    (format 2.0; ``header_pad`` extra spaces inflate the header)."""
    import struct

    header = f"{{'descr': {descr!r}, 'fortran_order': False, 'shape': {shape!r}, }}"
    header += " " * header_pad
    header += " " * (-(12 + len(header) + 1) % 64) + "\n"
    return b"\x93NUMPY\x02\x00" + struct.pack("<I", len(header)) + header.encode() + data


def write_members(path: Path, members: dict[str, bytes]) -> Path:
    """Write an uncompressed ``.npz`` whose members are the given raw ``.npy`` bytes."""
    import zipfile

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, data in members.items():
            zf.writestr(f"{name}.npy", data)
    return path


def npz_members(path: Path) -> dict[str, bytes]:
    """The raw ``.npy`` bytes of every member of an ``.npz`` (member name without .npy)."""
    import zipfile

    with zipfile.ZipFile(path) as zf:
        return {i.filename[:-4]: zf.read(i) for i in zf.infolist()}


def rehash_manifest(root: Path) -> None:
    """Rewrite a dataset's manifest so its file hashes and content_hash match the files."""
    from t2fpv_bench.dataset.format import MANIFEST, content_hash
    from t2fpv_bench.raw import sha256_file

    manifest = json.loads((root / MANIFEST).read_text())
    manifest["files"] = {rel: sha256_file(root / rel) for rel in manifest["files"]}
    manifest["content_hash"] = content_hash(manifest)
    (root / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


# ------------------------------------------------------------------------------ slow builds


def slow_unit(unit: Any) -> Any:
    """Stand-in for ``build._run_unit``: append this worker's pid to ``$T2FPV_TEST_PIDS``, then
    sleep ``$T2FPV_TEST_SLEEP`` seconds (default 60) and fail (a unit that never finishes)."""
    with open(os.environ["T2FPV_TEST_PIDS"], "a") as fh:
        fh.write(f"{os.getpid()}\n")
    time.sleep(float(os.environ.get("T2FPV_TEST_SLEEP", "60")))
    raise RuntimeError("slow_unit is not meant to finish")


def default_sigint() -> None:
    """``preexec_fn`` of a child that a test interrupts: SIGINT back to its default.

    A shell without job control starts background commands (``cmd &``, ``nohup``) with SIGINT
    ignored, and children inherit that, so Python would never raise KeyboardInterrupt there.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
