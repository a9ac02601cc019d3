"""The identity of a raw split file's values, independent of how the file is formatted.

The byte sha256 of a raw file (``RawTrajectories.sha256``) changes with line endings, trailing
spaces or the number of digits written, although the trajectories do not.  The perception's
randomness and the builder's de-duplication are keyed on :func:`values_sha256` instead: the
sha256 of the parsed dense table (sorted frame ids, sorted pedestrian ids, presence mask and
the float64 coordinates of present cells), so two files that parse to the same values build
the same dataset.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from t2fpv_bench.raw import RawTrajectories

#: Prefix of the hashed byte stream (a new value scheme would change it).
_SCHEME = b"t2fpv-bench raw values v1\n"


def values_sha256(traj: RawTrajectories) -> str:
    """Return the hex sha256 of the parsed values of ``traj`` (its canonical raw hash).

    Covers ``frames`` int64 [T], ``ped_ids`` int64 [P], the presence mask bool [T, P] and the
    coordinates float64 [T, P, 2] of present cells (little-endian, absent cells as 0.0); the
    file's name and byte hash are not part of it.
    """
    present = traj.present
    xy = np.where(present[..., None], traj.xy, 0.0) + 0.0  # + 0.0 folds -0.0 into 0.0
    h = hashlib.sha256(_SCHEME)
    for arr in (np.asarray(traj.frames, "<i8"), np.asarray(traj.ped_ids, "<i8"),
                np.asarray(present.shape, "<i8"), np.asarray(present, "u1"),
                np.asarray(xy, "<f8")):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def raw_values(raw_dir: str | os.PathLike[str]) -> dict[str, str]:
    """The :func:`values_sha256` of every split file of a raw tree, by its name relative to
    ``raw_dir`` (``fold/split/file.txt``), sorted: what a build records as ``raw_values``."""
    from t2fpv_bench.raw import FOLDS, SPLITS, read_split_file, split_files

    raw_dir = Path(raw_dir)
    out = {}
    for fold in FOLDS:
        for split in SPLITS:
            for path in split_files(raw_dir, fold, split):
                name = path.relative_to(raw_dir).as_posix()
                out[name] = values_sha256(read_split_file(path, name))
    return dict(sorted(out.items()))
