"""Writing files so that a reader never sees half of one: temporary sibling, then rename."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from t2fpv_bench.errors import OutputError, os_error_line

#: Bytes of the target's name kept in a temporary sibling's name (the rest is a short tag), so
#: that the sibling of any legal name (up to 255 bytes) is itself a legal name.
TEMP_NAME_PREFIX_BYTES = 64
_serial = itertools.count()


def temp_sibling(path: str | os.PathLike[str], tag: str = "tmp") -> Path:
    """A hidden name next to ``path`` for a temporary file or directory: at most
    :data:`TEMP_NAME_PREFIX_BYTES` bytes of ``path``'s name, ``tag``, the process id and a
    per-process serial (two in one process never collide)."""
    path = Path(path)
    prefix = path.name.encode("utf-8", "surrogateescape")[:TEMP_NAME_PREFIX_BYTES].decode(
        "utf-8", "ignore")
    return path.with_name(f".{prefix}.{tag}-{os.getpid()}-{next(_serial)}")


def hide_temporary(exc: OSError, tmp: str | os.PathLike[str],
                   path: str | os.PathLike[str]) -> OSError:
    """Make ``exc`` name ``path`` where it names the temporary ``tmp`` (or a file below it),
    so that no message shows an internal name; a rename ``tmp -> path`` names ``path`` once."""
    hidden, target = str(tmp), str(path)
    for attr in ("filename", "filename2"):
        value = getattr(exc, attr)
        if isinstance(value, str) and value.startswith(hidden):
            setattr(exc, attr, target + value[len(hidden):])
    if exc.filename2 is not None and exc.filename2 == exc.filename:
        exc.filename2 = None
    return exc


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` to write; on success it replaces ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was; an
    ``OSError`` about the temporary file names ``path`` instead (the temporary name is never
    shown), and one that names no file (disk full: ENOSPC, EIO, EFBIG) becomes an
    :class:`OutputError` naming ``path``.  The parent directory is created if needed, and
    removed again (with any parents created) when the write fails.
    """
    path = Path(path)
    created = [p for p in (path.parent, *path.parent.parents) if not p.exists()]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(path)
    done = False
    try:
        yield tmp
        os.replace(tmp, path)
        done = True
    except OSError as exc:
        if exc.filename is None:  # a write into tmp: say which file it was for
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        hide_temporary(exc, tmp, path)
        raise
    finally:
        tmp.unlink(missing_ok=True)
        if not done:
            remove_empty_dirs(created)


def remove_empty_dirs(dirs: list[Path]) -> None:
    """Remove ``dirs`` (deepest first) while they are empty; stop at the first that is not."""
    for directory in dirs:
        try:
            directory.rmdir()
        except OSError:
            break


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, flushed to disk before the rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def check_writable_dir(directory: str | os.PathLike[str], what: str) -> Path:
    """Make sure ``directory`` exists (creating it and its parents) and accepts new files,
    before any expensive work; else raise :class:`OutputError` naming it and the reason."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write {what} into {directory}: "
                          f"{os_error_line(exc)}") from None
    _probe(directory, f"cannot write {what} into {directory}")
    return directory


def check_output_file(path: str | os.PathLike[str], what: str, force: bool = False) -> Path:
    """Check, before any work, that ``path`` can be written as a new file: not a directory,
    not an existing file unless ``force``, its directory creatable and writable.  Creates
    nothing."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} {path} is a directory; expected a file name")
    if path.exists() and not force:
        raise OutputError(f"{what} {path} already exists (pass --force to replace it)")
    if path.parent.is_dir():
        _probe(path.parent, f"cannot write {what} into {path.parent}")
    else:  # created when the file is written (atomic_path), not before the work
        check_output_dir(path.parent, f"directory of the {what}")
    return path


def check_output_dir(path: str | os.PathLike[str], what: str) -> Path:
    """Check, before any work, that directory ``path`` can be created (or is one) and
    written: not a file, no file above it, its nearest existing ancestor writable.  Creates
    nothing."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {path} is a file; expected a directory")
    for parent in path.parents:  # a file somewhere above: mkdir would fail later
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"cannot create {what} {path}: {parent} is a file")
            break
    existing = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    _probe(existing, f"cannot create {what} {path}")  # creates nothing but a probe file
    return path


def _probe(directory: Path, what: str) -> None:
    try:
        probe = directory / f".t2fpv-write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"{what}: {os_error_line(exc)}") from None
