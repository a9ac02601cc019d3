"""`t2fpv-bench data fetch`: download the 74 raw ETH/UCY split files from a pinned source.

The files come from the Social-STGCNN repository at a pinned commit (``datasets/<fold>/<split>/
<file>``), the Social GAN leave-one-out layout; every file is checked against the sha256 and size
pinned in :data:`t2fpv_bench.raw.MANIFEST` (metadata, not data).  Each file is written to a
temporary name and renamed into place once its hash matches; files already present with the right
hash are skipped (resume); failed connections are retried.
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
from t2fpv_bench.raw import MANIFEST, fetched_raw_dir, sha256_file

#: Pinned source repository and commit (see the raw data's SOURCE.txt).
SOURCE_REPO = "abduallahmohamed/Social-STGCNN"
SOURCE_COMMIT = "333d3a57b4d2705e129b21aefefa09c79b2b9ae1"
DEFAULT_BASE_URL = (
    f"https://raw.githubusercontent.com/{SOURCE_REPO}/{SOURCE_COMMIT}/datasets"
)
#: Environment variable overriding the base URL (a mirror, or a test server).
BASE_URL_ENV = "T2FPV_BENCH_FETCH_URL"
RETRIES = 3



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
