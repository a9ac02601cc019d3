"""Byte-deterministic ``.npz`` files.

``numpy.savez`` stamps every zip member with the current time, so two identical builds would
differ in bytes.  :func:`write_npz` writes the same layout as ``numpy.savez`` (an uncompressed
zip of ``<name>.npy`` members, written by ``numpy.lib.format``) with a fixed timestamp, members in
the given order; ``numpy.load`` reads it as usual.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from t2fpv_bench.atomic import atomic_path

_EPOCH = (1980, 1, 1, 0, 0, 0)


def write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` atomically (temp file + os.replace); no object arrays."""
    with (
        atomic_path(path) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf,
    ):
        for name, value in arrays.items():
            arr = np.ascontiguousarray(value)
            if arr.dtype.hasobject:
                raise TypeError(f"array {name!r} has an object dtype; not allowed in npz")
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=False)


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` file (``allow_pickle=False``)."""
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}
