"""`t2fpv-bench data fetch`: download the 74 raw ETH/UCY split files from a pinned source.

The files come from the Social-STGCNN repository at a pinned commit (``datasets/<fold>/<split>/
<file>``), the Social GAN leave-one-out layout; every file is checked against the sha256 and size
pinned in :data:`MANIFEST` below (metadata, not data).  Each file is written to a temporary name
and renamed into place once its hash matches; files already present with the right hash are
skipped (resume); failed connections are retried.
"""

from __future__ import annotations

import hashlib
import http.client
import os
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from t2fpv_bench.errors import RawDataError
from t2fpv_bench.progress import show_progress
from t2fpv_bench.raw import fetched_raw_dir, sha256_file

#: Pinned source repository and commit (see the raw data's SOURCE.txt).
SOURCE_REPO = "abduallahmohamed/Social-STGCNN"
SOURCE_COMMIT = "333d3a57b4d2705e129b21aefefa09c79b2b9ae1"
DEFAULT_BASE_URL = (
    f"https://raw.githubusercontent.com/{SOURCE_REPO}/{SOURCE_COMMIT}/datasets"
)
#: Environment variable overriding the base URL (a mirror, or a test server).
BASE_URL_ENV = "T2FPV_BENCH_FETCH_URL"
RETRIES = 3

#: (path relative to the raw root, sha256, size in bytes) of every split file.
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


@dataclass(frozen=True)
class FetchResult:
    """What a fetch did."""

    dest: Path
    downloaded: list[str]
    skipped: list[str]
    bytes_downloaded: int


def base_url(explicit: str | None = None) -> str:
    """Return the base URL: ``explicit``, else ``${BASE_URL_ENV}``, else the pinned source."""
    return (explicit or os.environ.get(BASE_URL_ENV) or DEFAULT_BASE_URL).rstrip("/")


def _download(url: str, tmp: Path, expected_bytes: int, on_bytes: Callable[[int], None],
              timeout: float) -> str:
    """Stream ``url`` into ``tmp``; return the sha256 of the bytes. Raise OSError on a short
    or failed transfer."""
    h = hashlib.sha256()
    got = 0
    with urllib.request.urlopen(url, timeout=timeout) as resp, open(tmp, "wb") as fh:
        while True:
            chunk = resp.read(1 << 16)
            if not chunk:
                break
            fh.write(chunk)
            h.update(chunk)
            got += len(chunk)
            on_bytes(len(chunk))
    if got < expected_bytes:
        raise OSError(f"connection ended after {got} of {expected_bytes} bytes")
    return h.hexdigest()


def fetch(dest: str | os.PathLike[str] | None = None, url: str | None = None,
          files: Sequence[str] | None = None, progress: bool = True, retries: int = RETRIES,
          backoff: float = 1.0, timeout: float = 60.0) -> FetchResult:
    """Download the split files (default: all 74) into ``dest`` (default: the fetched cache).

    Raise :class:`RawDataError` naming the file on a hash mismatch or when a download still
    fails after ``retries`` attempts; nothing is left under a final name that does not match,
    and a failed fetch removes the folders it created that stayed empty (files it completed
    are kept, so the next fetch resumes; :func:`t2fpv_bench.raw.resolve_raw_dir` refuses an
    incomplete cache, saying to fetch again).
    """
    from tqdm import tqdm

    from t2fpv_bench.atomic import check_output_dir

    root = Path(dest).expanduser() if dest is not None else fetched_raw_dir()
    check_output_dir(root, "raw data directory")  # before any download
    base = base_url(url)
    table = {p: (s, b) for p, s, b in MANIFEST}
    wanted = list(files) if files is not None else [p for p, _, _ in MANIFEST]
    for p in wanted:
        if p not in table:
            raise RawDataError(f"{p}: not a split file of the pinned manifest")
    todo, skipped = [], []
    for p in wanted:
        target = root / p
        if target.is_file() and target.stat().st_size == table[p][1] \
                and sha256_file(target) == table[p][0]:
            skipped.append(p)
        else:
            todo.append(p)
    total = sum(table[p][1] for p in todo)
    bar = tqdm(total=total, unit="B", unit_scale=True, desc="fetch raw ETH/UCY", file=sys.stderr,
               disable=not show_progress(progress) or not todo, dynamic_ncols=True)
    done_bytes = 0
    created: list[Path] = []  # directories this call made, deepest last
    ok = False
    try:
        for p in todo:
            sha, size = table[p]
            target = root / p
            created.extend(_mkdirs(target.parent))
            tmp = target.with_name(f".{target.name}.part-{os.getpid()}")
            for attempt in range(1, retries + 1):
                counted = 0

                def on_bytes(n: int) -> None:
                    nonlocal counted
                    counted += n
                    bar.update(n)

                try:
                    digest = _download(f"{base}/{p}", tmp, size, on_bytes, timeout)
                except (OSError, urllib.error.URLError, http.client.HTTPException) as exc:
                    bar.update(-counted)
                    tmp.unlink(missing_ok=True)
                    if attempt == retries:
                        raise RawDataError(
                            f"{p}: download from {base}/{p} failed after {retries} "
                            f"attempts ({exc})"
                        ) from None
                    time.sleep(backoff * attempt)
                    continue
                if digest != sha:
                    tmp.unlink(missing_ok=True)
                    raise RawDataError(
                        f"{p}: sha256 mismatch for {base}/{p} (got {digest}, expected "
                        f"{sha}); the file was not saved"
                    )
                os.replace(tmp, target)
                done_bytes += size
                break
        ok = True
    finally:
        bar.close()
        if not ok:  # leave no empty folder that looks like a (broken) raw tree
            for d in reversed(created):
                _rmdir_if_empty(d)
    return FetchResult(root, todo, skipped, done_bytes)


def _mkdirs(path: Path) -> list[Path]:
    """Create ``path`` and its missing parents; return those created, outermost first."""
    missing = [d for d in (path, *path.parents) if not d.exists()][::-1]
    path.mkdir(parents=True, exist_ok=True)
    return missing


def _rmdir_if_empty(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:  # not empty (files fetched before the failure stay), or already gone
        pass
