"""One process per run directory: an exclusive lock held while a run works there."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from t2fpv_bench.atomic import remove_empty_dirs
from t2fpv_bench.runs.config import RunError

LOCK_NAME = ".lock"


@contextmanager
def run_lock(run_dir: Path) -> Iterator[None]:
    """Hold ``run_dir``'s lock (creating ``run_dir`` as needed); a second holder is refused at
    once with one clear line.  The operating system releases the lock when the process dies,
    SIGKILL included.  On leaving, however it is left (an error, Ctrl-C), the lock file is
    removed, and so are the directories this call created when nothing else was written into
    them: a run that fails before any work leaves nothing behind."""
    run_dir = Path(run_dir)
    created = [p for p in (run_dir, *run_dir.parents) if not p.exists()]
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK_NAME
    try:
        fd = _acquire(path, run_dir)
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield
        finally:
            path.unlink(missing_ok=True)  # while still held: no one can hold this file now
            os.close(fd)
    finally:
        remove_empty_dirs(created)


def _acquire(path: Path, run_dir: Path) -> int:
    """An open descriptor of ``path`` with its exclusive lock held.  The lock file is removed
    by a holder on leaving, so a lock won on a file already unlinked is retried on the new
    one."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise RunError(f"{run_dir} is in use by another t2fpv-bench run (pid {holder}); "
                           "wait for it to finish or pass another --out") from None
        try:
            current = os.stat(path)
        except FileNotFoundError:
            current = None
        mine = os.fstat(fd)
        if current is not None and (current.st_ino, current.st_dev) == (mine.st_ino,
                                                                        mine.st_dev):
            return fd
        os.close(fd)  # the holder before us removed it between our open and our lock
