"""Unfinished build directories: a build writes into a hidden ``.<name>.partial-*`` sibling
and renames it into place when complete.  While it runs, the directory holds a lock that the
operating system releases when the process dies (SIGKILL included), so the next build into the
same parent can tell a killed build's leftovers from a running build's work and remove them."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Any

try:  # POSIX: partial directories of running builds are marked by a lock the OS releases
    import fcntl
except ImportError:  # pragma: no cover - Windows: stale partial dirs are judged by age only
    fcntl = None  # type: ignore[assignment]

#: The lock file inside a partial directory.
PARTIAL_LOCK = ".lock"
#: A partial directory without a lock file is stale once untouched this long (seconds).
STALE_AFTER_S = 600.0


def lock_partial(tmp: Path) -> Any:
    """Mark ``tmp`` as the partial directory of a running build: an exclusive lock on
    ``tmp/.lock`` that the OS drops when this process ends, however it ends (SIGKILL too).
    Return the open lock file (keep it open while building)."""
    fh = open(tmp / PARTIAL_LOCK, "w")  # noqa: SIM115 - held for the whole build
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    if fcntl is not None:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fh


def partial_is_stale(path: Path, now: float) -> bool:
    """True when no running build owns the partial directory ``path``: its lock file is not
    locked, or (no lock file, e.g. an older build, or no ``fcntl``) it is untouched for
    :data:`STALE_AFTER_S` seconds."""
    lock = path / PARTIAL_LOCK
    if fcntl is None or not lock.is_file():
        return now - path.stat().st_mtime > STALE_AFTER_S
    try:
        fd = os.open(lock, os.O_RDONLY)  # never creates it (a finishing build removes it)
    except OSError:
        return False  # gone meanwhile: its build is just renaming it into place
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False  # held (BlockingIOError): a build is writing there now
    finally:
        os.close(fd)
    return True


def clean_stale_partials(parent: str | os.PathLike[str]) -> list[Path]:
    """Remove the ``.<name>.partial-*`` directories in ``parent`` left by builds that were
    killed (SIGKILL, power loss) before they could clean up; return those removed.  The
    partial directory of a build still running is never touched (see :func:`lock_partial`).
    """
    parent = Path(parent)
    if not parent.is_dir():
        return []
    removed = []
    now = time.time()
    for path in sorted(parent.glob(".*.partial-*")):
        try:
            if path.is_dir() and not path.is_symlink() and partial_is_stale(path, now):
                shutil.rmtree(path)
                removed.append(path)
        except OSError:  # vanished meanwhile, or not ours to delete: leave it
            continue
    return removed
