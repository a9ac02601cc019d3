"""Raw ETH/UCY split files (Social GAN leave-one-out layout): locating, reading, validating.

Layout: ``<raw>/<fold>/<split>/<file>.txt`` with four whitespace-separated columns
``frame_id ped_id x y`` (metres).  Every file is kept separate (univ's two test files restart
their pedestrian ids).  A file is read into a dense :class:`RawTrajectories` table.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from t2fpv_bench.errors import RawDataError

FOLDS: tuple[str, ...] = ("eth", "hotel", "univ", "zara1", "zara2")
SPLITS: tuple[str, ...] = ("train", "val", "test")

#: Environment variable naming a raw data directory.
RAW_ENV = "T2FPV_BENCH_RAW"
#: Environment variable overriding the cache root (fetched raw data, built datasets).
CACHE_ENV = "T2FPV_BENCH_CACHE"


def cache_root() -> Path:
    """Return the cache directory (``$T2FPV_BENCH_CACHE`` or ``~/.cache/t2fpv-bench``)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "t2fpv-bench"


def fetched_raw_dir() -> Path:
    """Return where ``t2fpv-bench data fetch`` puts the raw files by default."""
    return cache_root() / "raw" / "eth_ucy"


def resolve_raw_dir(raw: str | os.PathLike[str] | None = None) -> Path:
    """Return the raw data directory: ``raw`` if given, else ``$T2FPV_BENCH_RAW``, else the
    fetched cache.  Raise :class:`RawDataError` saying how to get the data when none exists,
    and saying to run ``data fetch`` again when the cache holds only part of the 74 files."""
    if raw is not None:
        path = Path(raw).expanduser()
        if not path.is_dir():
            raise RawDataError(f"raw data directory {path} does not exist (given with --raw)")
        return path
    env = os.environ.get(RAW_ENV)
    if env:
        path = Path(env).expanduser()
        if not path.is_dir():
            raise RawDataError(f"raw data directory {path} does not exist (from ${RAW_ENV})")
        return path
    path = fetched_raw_dir()
    if path.is_dir() and any(p.is_file() for p in path.rglob("*.txt")):
        missing = missing_fetched_files(path)
        if missing:
            raise RawDataError(
                f"the raw data cache {path} is incomplete ({len(missing)} split files missing, "
                f"e.g. {missing[0]}; a 'data fetch' did not finish): run 't2fpv-bench data "
                "fetch' again to complete it, or pass --raw DIR"
            )
        return path
    raise RawDataError(
        "no raw ETH/UCY data: pass --raw DIR, set "
        f"${RAW_ENV}=DIR, or download it with 't2fpv-bench data fetch' (into {path})"
    )


def missing_fetched_files(root: Path) -> list[str]:
    """Return the split files of the pinned download manifest absent under ``root``."""
    from t2fpv_bench.fetch import MANIFEST

    return [rel for rel, _, _ in MANIFEST if not (root / rel).is_file()]


def natural_key(name: str) -> list[object]:
    """Sort key that orders embedded numbers numerically (``a2`` before ``a10``)."""
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name)]


def split_files(raw_dir: Path, fold: str, split: str) -> list[Path]:
    """Return the split files of ``fold``/``split``, natural-sorted by file name."""
    folder = raw_dir / fold / split
    if not folder.is_dir():
        raise RawDataError(
            f"missing raw folder {folder}: expected <raw>/{fold}/{split}/*.txt "
            "(Social GAN leave-one-out layout)"
        )
    files = sorted(folder.glob("*.txt"), key=lambda p: natural_key(p.name))
    if not files:
        raise RawDataError(f"raw folder {folder} holds no .txt split files")
    return files


def sha256_file(path: Path) -> str:
    """Return the hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class RawTrajectories:
    """One raw split file as a dense table.

    ``xy[t, p]`` is pedestrian ``ped_ids[p]`` at frame ``frames[t]`` (NaN where absent).
    ``sha256`` identifies the file's content; ``name`` is its path relative to the raw root.
    """

    name: str
    sha256: str
    frames: np.ndarray  # int64 [T], sorted unique frame ids
    ped_ids: np.ndarray  # int64 [P], sorted unique pedestrian ids
    xy: np.ndarray  # float64 [T, P, 2], NaN where absent

    @property
    def present(self) -> np.ndarray:
        """bool [T, P]: pedestrian present in frame."""
        return ~np.isnan(self.xy[..., 0])


def _fail(path: Path | str, line: int, what: str) -> RawDataError:
    return RawDataError(f"{path}:{line}: {what}")


def parse_split_text(text: str, path: Path | str, name: str | None = None) -> RawTrajectories:
    """Parse the text of a split file; errors name the file and line."""
    lines = text.splitlines()
    rows: list[list[str]] = []
    line_no: list[int] = []
    for i, ln in enumerate(lines, start=1):
        fields = ln.split()
        if not fields:
            continue
        if len(fields) != 4:
            raise _fail(
                path, i, f"expected 4 columns 'frame_id ped_id x y', found {len(fields)}"
            )
        rows.append(fields)
        line_no.append(i)
    if not rows:
        raise RawDataError(f"{path}: file is empty (expected rows 'frame_id ped_id x y')")
    try:
        arr = np.array(rows, dtype=np.float64)
    except ValueError:
        for fields, i in zip(rows, line_no, strict=True):
            for col, tok in zip(("frame_id", "ped_id", "x", "y"), fields, strict=True):
                try:
                    float(tok)
                except ValueError:
                    raise _fail(path, i, f"{col} {tok!r} is not a number") from None
        raise
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        i = line_no[int(np.argmin(finite))]
        raise _fail(path, i, "non-finite value (expected finite numbers)")
    ints = arr[:, :2]
    integral = (ints == np.round(ints)).all(axis=1)
    if not integral.all():
        i = line_no[int(np.argmin(integral))]
        raise _fail(path, i, "frame_id and ped_id must be integers")
    frame = arr[:, 0].astype(np.int64)
    ped = arr[:, 1].astype(np.int64)
    frames, t_idx = np.unique(frame, return_inverse=True)
    peds, p_idx = np.unique(ped, return_inverse=True)
    cell = t_idx * len(peds) + p_idx
    order = np.argsort(cell, kind="stable")
    dup = np.nonzero(cell[order][1:] == cell[order][:-1])[0]
    if dup.size:
        second = order[dup[0] + 1]
        first = order[dup[0]]
        raise _fail(
            path,
            line_no[max(first, second)],
            f"duplicate row for frame {frame[second]} ped {ped[second]} "
            f"(first at line {line_no[min(first, second)]}); expected one row per (frame, ped)",
        )
    xy = np.full((len(frames), len(peds), 2), np.nan)
    xy[t_idx, p_idx] = arr[:, 2:4]
    digest = hashlib.sha256(text.encode()).hexdigest()
    return RawTrajectories(name or str(path), digest, frames, peds, xy)


def read_split_file(path: Path, name: str | None = None) -> RawTrajectories:
    """Read and validate one split file (``name`` defaults to the path)."""
    path = Path(path)
    if not path.is_file():
        raise RawDataError(f"{path}: raw split file not found")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RawDataError(f"{path}: not a UTF-8 text file ({exc.reason})") from None
    traj = parse_split_text(text, path, name)
    # hash the bytes as stored, so the sha256 matches MANIFEST.txt / sha256sum
    return RawTrajectories(traj.name, hashlib.sha256(data).hexdigest(), traj.frames,
                           traj.ped_ids, traj.xy)
