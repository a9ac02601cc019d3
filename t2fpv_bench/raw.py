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

#: The pinned download (``data fetch``, :mod:`t2fpv_bench.fetch`): (path relative to the raw
#: root, sha256, size in bytes) of every split file.
MANIFEST: tuple[tuple[str, str, int], ...] = (
    ("eth/test/biwi_eth.txt",
     "cf8d3fd342a15f409ebc2a1fc76b91a0f06390bd21f1e11410f3859331ab082b", 116970),
    ("eth/train/biwi_hotel_train.txt",
     "f3f485043273e3d972efd73770df0021ec7d3d5135f60d2e2ca5809f68d6f104", 117490),
    ("eth/train/crowds_zara01_train.txt",
     "5b2ff1a334f4b3e8595e0ee898874b1795561db7bde97e90cbc4a1382c8c3d56", 171116),
    ("eth/train/crowds_zara02_train.txt",
     "9fd606341135d7d211c3af259c9eb2c25e4c7035efc43d3007ceeef6f954b247", 306018),
    ("eth/train/crowds_zara03_train.txt",
     "d38a0a6cd1e24adadbb3b15cac97b747e5c6ace2c59d457d805f38a4d91d5a03", 146945),
    ("eth/train/students001_train.txt",
     "f41a0a63301e1c15104205c4a1540db477ddc3330ee2801a976d7b9fc238a63e", 738442),
    ("eth/train/students003_train.txt",
     "85fe6324e9a0b94acb21617eb0331f543fe5ebf0caee1e253794bca554f35daf", 629898),
    ("eth/train/uni_examples_train.txt",
     "06866bea5c2f589094473371e9fb6b653c7af95e5f748434bc1024544c5e1c7a", 89740),
    ("eth/val/biwi_hotel_val.txt",
     "5c6026c5c6feb81295187e2e063d86197344428811ac2ae98a45bdfb5dfa79ed", 39395),
    ("eth/val/crowds_zara01_val.txt",
     "d5212e4e3289aa44365e5ce34a476ef2a4208c89bd6a29204ece097c7f33c157", 34595),
    ("eth/val/crowds_zara02_val.txt",
     "361949e5655814680e1185bdd23344932f7b6ccc0d7120c34b523495d0fc69f8", 86209),
    ("eth/val/crowds_zara03_val.txt",
     "60d464e21fd3851fab146ec3b35d0db4155b3c057f4b46050336eac59314f0f5", 52889),
    ("eth/val/students001_val.txt",
     "dc8f3147820e80642903041b017292eb03ea5df81ffd2974b47a725d8ffeb394", 141272),
    ("eth/val/students003_val.txt",
     "b7aa6dcedba0e9036272dc363e2a25e6bb80d7485d75dcb3fff918ce01b10e24", 94381),
    ("eth/val/uni_examples_val.txt",
     "436dfa865ffab37957e928e227a1b6cc836ab0e6b7652abbf5d06cdf5638dee4", 19567),
    ("hotel/test/biwi_hotel.txt",
     "9caa771bb9153d6b809dd0916b6f86761b641e6bbb15e766c1de3133fbbb7fcf", 143799),
    ("hotel/train/biwi_eth_train.txt",
     "7905d1337f8466c3ebcd80e8264158209370e939774a371d215491256128407e", 83681),
    ("hotel/train/crowds_zara01_train.txt",
     "5b2ff1a334f4b3e8595e0ee898874b1795561db7bde97e90cbc4a1382c8c3d56", 171116),
    ("hotel/train/crowds_zara02_train.txt",
     "9fd606341135d7d211c3af259c9eb2c25e4c7035efc43d3007ceeef6f954b247", 306018),
    ("hotel/train/crowds_zara03_train.txt",
     "d38a0a6cd1e24adadbb3b15cac97b747e5c6ace2c59d457d805f38a4d91d5a03", 146945),
    ("hotel/train/students001_train.txt",
     "f41a0a63301e1c15104205c4a1540db477ddc3330ee2801a976d7b9fc238a63e", 738442),
    ("hotel/train/students003_train.txt",
     "85fe6324e9a0b94acb21617eb0331f543fe5ebf0caee1e253794bca554f35daf", 629898),
    ("hotel/train/uni_examples_train.txt",
     "06866bea5c2f589094473371e9fb6b653c7af95e5f748434bc1024544c5e1c7a", 89740),
    ("hotel/val/biwi_eth_val.txt",
     "ed19f8ee52e024788658d70060c1452b991aa506b78ea649c74f79e075ad20b9", 44273),
    ("hotel/val/crowds_zara01_val.txt",
     "d5212e4e3289aa44365e5ce34a476ef2a4208c89bd6a29204ece097c7f33c157", 34595),
    ("hotel/val/crowds_zara02_val.txt",
     "361949e5655814680e1185bdd23344932f7b6ccc0d7120c34b523495d0fc69f8", 86209),
    ("hotel/val/crowds_zara03_val.txt",
     "60d464e21fd3851fab146ec3b35d0db4155b3c057f4b46050336eac59314f0f5", 52889),
    ("hotel/val/students001_val.txt",
     "dc8f3147820e80642903041b017292eb03ea5df81ffd2974b47a725d8ffeb394", 141272),
    ("hotel/val/students003_val.txt",
     "b7aa6dcedba0e9036272dc363e2a25e6bb80d7485d75dcb3fff918ce01b10e24", 94381),
    ("hotel/val/uni_examples_val.txt",
     "436dfa865ffab37957e928e227a1b6cc836ab0e6b7652abbf5d06cdf5638dee4", 19567),
    ("univ/test/students001.txt",
     "a6d87f278d94136fe39b8be91555487a29ac77259ae403b9dba2d5c18caf7b5b", 879714),
    ("univ/test/students003.txt",
     "e25798b660634330aa89f8bb259425de720e84d0873902726c1d1f4ccff21d6c", 724279),
    ("univ/train/biwi_eth_train.txt",
     "7905d1337f8466c3ebcd80e8264158209370e939774a371d215491256128407e", 83681),
    ("univ/train/biwi_hotel_train.txt",
     "f3f485043273e3d972efd73770df0021ec7d3d5135f60d2e2ca5809f68d6f104", 117490),
    ("univ/train/crowds_zara01_train.txt",
     "5b2ff1a334f4b3e8595e0ee898874b1795561db7bde97e90cbc4a1382c8c3d56", 171116),
    ("univ/train/crowds_zara02_train.txt",
     "9fd606341135d7d211c3af259c9eb2c25e4c7035efc43d3007ceeef6f954b247", 306018),
    ("univ/train/crowds_zara03_train.txt",
     "d38a0a6cd1e24adadbb3b15cac97b747e5c6ace2c59d457d805f38a4d91d5a03", 146945),
    ("univ/train/uni_examples_train.txt",
     "06866bea5c2f589094473371e9fb6b653c7af95e5f748434bc1024544c5e1c7a", 89740),
    ("univ/val/biwi_eth_val.txt",
     "ed19f8ee52e024788658d70060c1452b991aa506b78ea649c74f79e075ad20b9", 44273),
    ("univ/val/biwi_hotel_val.txt",
     "5c6026c5c6feb81295187e2e063d86197344428811ac2ae98a45bdfb5dfa79ed", 39395),
    ("univ/val/crowds_zara01_val.txt",
     "d5212e4e3289aa44365e5ce34a476ef2a4208c89bd6a29204ece097c7f33c157", 34595),
    ("univ/val/crowds_zara02_val.txt",
     "361949e5655814680e1185bdd23344932f7b6ccc0d7120c34b523495d0fc69f8", 86209),
    ("univ/val/crowds_zara03_val.txt",
     "60d464e21fd3851fab146ec3b35d0db4155b3c057f4b46050336eac59314f0f5", 52889),
    ("univ/val/uni_examples_val.txt",
     "436dfa865ffab37957e928e227a1b6cc836ab0e6b7652abbf5d06cdf5638dee4", 19567),
    ("zara1/test/crowds_zara01.txt",
     "1147a1962a09abfb86f28c6cddcac862e095a0cf129b3016385b69eacdd09d85", 205711),
    ("zara1/train/biwi_eth_train.txt",
     "7905d1337f8466c3ebcd80e8264158209370e939774a371d215491256128407e", 83681),
    ("zara1/train/biwi_hotel_train.txt",
     "f3f485043273e3d972efd73770df0021ec7d3d5135f60d2e2ca5809f68d6f104", 117490),
    ("zara1/train/crowds_zara02_train.txt",
     "9fd606341135d7d211c3af259c9eb2c25e4c7035efc43d3007ceeef6f954b247", 306018),
    ("zara1/train/crowds_zara03_train.txt",
     "d38a0a6cd1e24adadbb3b15cac97b747e5c6ace2c59d457d805f38a4d91d5a03", 146945),
    ("zara1/train/students001_train.txt",
     "f41a0a63301e1c15104205c4a1540db477ddc3330ee2801a976d7b9fc238a63e", 738442),
    ("zara1/train/students003_train.txt",
     "85fe6324e9a0b94acb21617eb0331f543fe5ebf0caee1e253794bca554f35daf", 629898),
    ("zara1/train/uni_examples_train.txt",
     "06866bea5c2f589094473371e9fb6b653c7af95e5f748434bc1024544c5e1c7a", 89740),
    ("zara1/val/biwi_eth_val.txt",
     "ed19f8ee52e024788658d70060c1452b991aa506b78ea649c74f79e075ad20b9", 44273),
    ("zara1/val/biwi_hotel_val.txt",
     "5c6026c5c6feb81295187e2e063d86197344428811ac2ae98a45bdfb5dfa79ed", 39395),
    ("zara1/val/crowds_zara02_val.txt",
     "361949e5655814680e1185bdd23344932f7b6ccc0d7120c34b523495d0fc69f8", 86209),
    ("zara1/val/crowds_zara03_val.txt",
     "60d464e21fd3851fab146ec3b35d0db4155b3c057f4b46050336eac59314f0f5", 52889),
    ("zara1/val/students001_val.txt",
     "dc8f3147820e80642903041b017292eb03ea5df81ffd2974b47a725d8ffeb394", 141272),
    ("zara1/val/students003_val.txt",
     "b7aa6dcedba0e9036272dc363e2a25e6bb80d7485d75dcb3fff918ce01b10e24", 94381),
    ("zara1/val/uni_examples_val.txt",
     "436dfa865ffab37957e928e227a1b6cc836ab0e6b7652abbf5d06cdf5638dee4", 19567),
    ("zara2/test/crowds_zara02.txt",
     "8a649d0f8c9ae75c87c4d23a85f892786b0aa30266e996c7be03e69dafff22ff", 392227),
    ("zara2/train/biwi_eth_train.txt",
     "7905d1337f8466c3ebcd80e8264158209370e939774a371d215491256128407e", 83681),
    ("zara2/train/biwi_hotel_train.txt",
     "f3f485043273e3d972efd73770df0021ec7d3d5135f60d2e2ca5809f68d6f104", 117490),
    ("zara2/train/crowds_zara01_train.txt",
     "5b2ff1a334f4b3e8595e0ee898874b1795561db7bde97e90cbc4a1382c8c3d56", 171116),
    ("zara2/train/crowds_zara03_train.txt",
     "d38a0a6cd1e24adadbb3b15cac97b747e5c6ace2c59d457d805f38a4d91d5a03", 146945),
    ("zara2/train/students001_train.txt",
     "f41a0a63301e1c15104205c4a1540db477ddc3330ee2801a976d7b9fc238a63e", 738442),
    ("zara2/train/students003_train.txt",
     "85fe6324e9a0b94acb21617eb0331f543fe5ebf0caee1e253794bca554f35daf", 629898),
    ("zara2/train/uni_examples_train.txt",
     "06866bea5c2f589094473371e9fb6b653c7af95e5f748434bc1024544c5e1c7a", 89740),
    ("zara2/val/biwi_eth_val.txt",
     "ed19f8ee52e024788658d70060c1452b991aa506b78ea649c74f79e075ad20b9", 44273),
    ("zara2/val/biwi_hotel_val.txt",
     "5c6026c5c6feb81295187e2e063d86197344428811ac2ae98a45bdfb5dfa79ed", 39395),
    ("zara2/val/crowds_zara01_val.txt",
     "d5212e4e3289aa44365e5ce34a476ef2a4208c89bd6a29204ece097c7f33c157", 34595),
    ("zara2/val/crowds_zara03_val.txt",
     "60d464e21fd3851fab146ec3b35d0db4155b3c057f4b46050336eac59314f0f5", 52889),
    ("zara2/val/students001_val.txt",
     "dc8f3147820e80642903041b017292eb03ea5df81ffd2974b47a725d8ffeb394", 141272),
    ("zara2/val/students003_val.txt",
     "b7aa6dcedba0e9036272dc363e2a25e6bb80d7485d75dcb3fff918ce01b10e24", 94381),
    ("zara2/val/uni_examples_val.txt",
     "436dfa865ffab37957e928e227a1b6cc836ab0e6b7652abbf5d06cdf5638dee4", 19567),
)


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
