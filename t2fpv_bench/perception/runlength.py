"""Run-length encoding of the rows of a label image, and label boxes from the runs.

The render counts each body's visible pixels from the runs of its label (cheaper than a
histogram over long runs of one value) and takes an occluded body's box of visible pixels from
them (:mod:`t2fpv_bench.perception.render`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class LabelRuns:
    """The horizontal runs of equal labels of a label window of width ``width``, in row-major
    order: run ``k`` holds label ``label[k]`` from flat window index ``flat[k]`` (row
    ``flat // width``, column ``flat % width``) for ``length[k]`` pixels (int64 [K] each)."""

    label: np.ndarray
    flat: np.ndarray
    length: np.ndarray
    width: int


def label_runs(labels: np.ndarray) -> LabelRuns:
    """Run-length encode the rows of ``labels`` [h, w] (uint8 or uint16, h, w >= 1).

    One pass over the window, flattened row-major, marks where the label changes and where a
    row begins; the runs start at the marks.
    """
    h, w = labels.shape
    size = h * w
    flat = np.ascontiguousarray(labels).reshape(size)  # the window is a view of the image
    change = np.empty(size, dtype=bool)
    np.not_equal(flat[1:], flat[:-1], out=change[1:])
    change[::w] = True  # every row opens with a run (a run never crosses a row end)
    start = np.flatnonzero(change)
    # a run ends where the next one starts
    length = np.empty_like(start)
    np.subtract(start[1:], start[:-1], out=length[:-1])
    length[-1] = size - start[-1]
    return LabelRuns(flat[start].astype(np.int64), start, length, w)


def run_boxes(runs: LabelRuns, wanted: np.ndarray, top: int | None = None) -> np.ndarray:
    """The (x0, y0, x1, y1) window pixel boxes float64 [len(wanted), 4] (``x1``, ``y1``
    exclusive) of the runs of each label in ``wanted`` [n] (distinct, each with a run);
    ``top``, where known, bounds every label of the runs and of ``wanted`` from above."""
    n = len(wanted)
    if top is None:
        top = max(int(runs.label.max()), int(wanted.max())) + 1
    slot = np.full(top, n, dtype=np.intp)
    slot[wanted] = np.arange(n)  # label -> its index in ``wanted``; n for the others
    k = slot[runs.label]
    sel = (k < n).nonzero()[0]
    ks = k[sel]
    start = runs.flat[sel]
    row = start // runs.width
    col = start - row * runs.width
    # rows x0, y0, x1, y1 over the groups (plus one unused group n), reduced in place
    box = np.empty((4, n + 1), dtype=np.int64)
    box[0] = runs.width
    box[1] = row[-1]
    box[2:] = 0
    np.minimum.at(box[0], ks, col)
    np.minimum.at(box[1], ks, row)
    np.maximum.at(box[2], ks, col + runs.length[sel])
    np.maximum.at(box[3], ks, row + 1)
    return box[:, :n].T.astype(np.float64)
