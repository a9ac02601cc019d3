"""Instance-segmentation render of the other pedestrians as seen from an ego camera.

The bodies' silhouettes (:mod:`t2fpv_bench.perception.projection`: upright cylinders projected
to fixed-point convex point sets, clipped at the near plane) are filled far to near with
``cv2.fillConvexPoly`` (painter's algorithm, sub-pixel precise), so the nearest wins.  Per body
the render returns its visible pixel count, the area of its un-occluded silhouette inside the
image and the area of the whole un-occluded silhouette (inside the image or not), from which
the detector derives occlusion and truncation at the image border, and on request the box of
its visible pixels; the silhouettes carry the box of the whole projected body (``extent``).  No
static scene occluders are modelled.

Speed: the label image is uint8 while the labels fit; the hulls are taken and filled on integer
points (one conversion for all bodies); the visible pixels are counted (and the boxes of
occluded bodies found) from one run-length encoding of the rows of the drawn window
(:mod:`t2fpv_bench.perception.runlength`; a histogram over long runs of one value is slower);
the image rectangle is intersected only with silhouettes that reach its border.  The results
are the same as a per-pixel histogram and a per-body pixel scan
(``tests/perception/test_render_equivalence.py``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from t2fpv_bench.perception.camera import to_camera
from t2fpv_bench.perception.params import PerceptionParams
from t2fpv_bench.perception.projection import (
    SCALE,
    SHIFT,
    BodyModel,
    Silhouettes,
    body_model,
    silhouettes,
)
from t2fpv_bench.perception.runlength import LabelRuns, label_runs, run_boxes

__all__ = ["BodyModel", "LabelRuns", "RenderResult", "Silhouettes", "body_model", "label_runs",
           "rasterise", "render_view", "run_boxes", "silhouettes"]


@functools.lru_cache(maxsize=8)
def _rect(width: int, height: int) -> np.ndarray:
    """The rectangle of a ``width`` x ``height`` image float32 [4, 2] in fixed point (pixel
    edges; read-only)."""
    rect = (np.array([[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5],
                      [-0.5, height - 0.5]], dtype=np.float32) * SCALE)
    rect.setflags(write=False)
    return rect


def _point_sets(sil: Silhouettes, bodies: np.ndarray) -> list[np.ndarray]:
    """The point sets of ``bodies`` [m] as int32 [n, 2] arrays (the fixed-point values are
    integers: the hull of the int32 points is the float32 hull's, as int32)."""
    sets = list(sil.points[bodies].astype(np.int32))
    if sil.clipped:
        cut = np.fromiter(sil.clipped, dtype=np.int64, count=len(sil.clipped))
        for k in np.flatnonzero(np.isin(bodies, cut)).tolist():  # the clipped bodies only
            sets[k] = sil.clipped[int(bodies[k])].astype(np.int32)
    return sets


def _fill(image: np.ndarray, sil: Silhouettes, rows: np.ndarray, vals: np.ndarray,
          params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    """Fill the silhouettes of bodies ``rows`` [m] far to near into ``image`` [H, W] with
    ``vals`` [m]; return their un-occluded areas (fixed point squared) inside the image and in
    total, float64 [m] each.

    A silhouette strictly inside the image lies in it whole: its in-image area is its area
    rounded to float32, as ``cv2.intersectConvexConvex`` reports it; only the others are
    intersected with the image rectangle.
    """
    w, h = params.image_width, params.image_height
    rect = _rect(w, h)
    order = np.argsort(-sil.distance[rows], kind="stable")  # far to near
    drawn = rows[order]
    hulls = []
    area = []
    for pts, val in zip(_point_sets(sil, drawn), vals[order].tolist(), strict=True):
        hull = cv2.convexHull(pts)
        cv2.fillConvexPoly(image, hull, val, cv2.LINE_8, SHIFT)
        hulls.append(hull)
        area.append(cv2.contourArea(hull))
    full = np.empty(len(rows))
    full[order] = area
    in_image = full.astype(np.float32).astype(np.float64)
    ext = sil.extent[drawn]
    inside = (ext[:, 0] > 0) & (ext[:, 1] > 0) & (ext[:, 2] < w) & (ext[:, 3] < h)
    for k in (~inside).nonzero()[0].tolist():  # silhouettes reaching the image border
        hull = hulls[k].astype(np.float32)
        in_image[order[k]] = cv2.intersectConvexConvex(hull, rect)[0]
    return in_image, full


def _visible_boxes(sil: Silhouettes, rows: np.ndarray, vals: np.ndarray, top: int,
                   visible: np.ndarray, in_image: np.ndarray, runs: LabelRuns,
                   corner: tuple[int, int], params: PerceptionParams) -> np.ndarray:
    """The (u0, v0, u1, v1) boxes float64 [m, 4] of the visible pixels of bodies ``rows`` [m]
    (labelled ``vals`` [m], all below ``top``, in the window encoded by ``runs``, whose corner
    is at image pixel ``corner`` (x, y); ``visible`` [m] pixels, ``in_image`` [m] un-occluded
    area inside the image in pixels; NaN where no pixel).

    An un-occluded body's box is its silhouette box clipped to the image (to the pixel edge
    rule); only occluded bodies take the box of their pixels.
    """
    vis_box = np.full((len(rows), 4), np.nan)
    seen = visible > 0
    clear = seen & (visible >= 0.98 * in_image)
    box = np.round(sil.extent[rows[clear]])
    # scalar bounds, as before: a box edge at -0.0 stays -0.0 (bytes of the built dataset)
    np.clip(box[:, 0::2], 0, params.image_width, out=box[:, 0::2])
    np.clip(box[:, 1::2], 0, params.image_height, out=box[:, 1::2])
    vis_box[clear] = box
    hidden = (seen & ~clear).nonzero()[0]
    if len(hidden):
        vis_box[hidden] = run_boxes(runs, vals[hidden], top) + (corner * 2)
    return vis_box


def _draw(image: np.ndarray, sil: Silhouettes, rows: np.ndarray, vals: np.ndarray,
          params: PerceptionParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                             tuple[slice, slice]]:
    """Draw the bodies ``rows`` [m >= 1] labelled ``vals`` [m] into the all-zero ``image``;
    return ``(visible, in_image, full, vis_box)`` (see :func:`rasterise`) and ``window``, the
    (rows, columns) slices of the image that hold every drawn pixel."""
    in_image, full = _fill(image, sil, rows, vals, params)
    area = SCALE * SCALE
    in_image /= area
    full /= area
    # every body's pixels lie in its bbox: scan the union of the boxes
    bb = sil.bbox[rows]
    x0, y0 = bb[:, :2].min(axis=0).tolist()
    x1, y1 = bb[:, 2:].max(axis=0).tolist()
    window = (slice(y0, y1 + 1), slice(x0, x1 + 1))
    runs = label_runs(image[window])
    top = int(vals.max()) + 1
    count = np.bincount(runs.label, weights=runs.length, minlength=top)
    visible = count[vals].astype(np.int64)
    vis_box = _visible_boxes(sil, rows, vals, top, visible, in_image, runs, (x0, y0), params)
    return visible, in_image, full, vis_box, window


def _label_image(params: PerceptionParams, top: int) -> np.ndarray:
    """A fresh all-zero label image [H, W] for labels below ``top``: uint8 where they fit."""
    return np.zeros((params.image_height, params.image_width),
                    dtype=np.uint8 if top <= 256 else np.uint16)


def rasterise(sil: Silhouettes, rows: np.ndarray, params: PerceptionParams,
              image: np.ndarray | None = None,
              values: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray,
                                                         np.ndarray, np.ndarray, np.ndarray]:
    """Draw the bodies ``rows`` (indices into ``sil``, all drawable) far to near into one image.

    Returns ``(labels, visible, in_image, full, vis_box)``: ``labels`` [H, W] (uint8 where the
    values fit, else uint16) with 0 = background and ``values[i]`` (distinct, 1 .. 65535;
    default ``i + 1``) = body ``rows[i]``; ``visible`` int64 [len(rows)] pixel counts;
    ``in_image`` and ``full`` float64 areas (pixels) of the un-occluded silhouettes inside the
    image and in total; ``vis_box`` float64 [len(rows), 4] the (u0, v0, u1, v1) box of each
    body's visible pixels in continuous image coordinates (pixel ``i`` covers ``[i, i + 1)``;
    NaN where none).  With a reusable all-zero uint8 or uint16 ``image`` buffer [H, W], the
    buffer is left all zero again and ``labels`` is None (a uint8 buffer is drawn into while
    the values fit in it; beyond, a fresh uint16 image is used).
    """
    rows = np.asarray(rows, dtype=np.int64)
    m = len(rows)
    reuse = image is not None
    vals = np.arange(1, m + 1) if values is None else np.asarray(values, dtype=np.int64)
    top = int(vals.max()) + 1 if m else 1
    if image is None or top > 1 << (8 * image.itemsize):
        image = _label_image(params, top)
    if m == 0:
        return ((None if reuse else image), np.zeros(0, dtype=np.int64), np.zeros(0),
                np.zeros(0), np.zeros((0, 4)))
    visible, in_image, full, vis_box, window = _draw(image, sil, rows, vals, params)
    if reuse:
        image[window] = 0
        return None, visible, in_image, full, vis_box
    return image, visible, in_image, full, vis_box


@dataclass(frozen=True, eq=False)
class RenderResult:
    """One ego view.  ``ids`` int32 [H, W]: index into the bodies passed, -1 background;
    ``visible`` int32 [N] pixel counts; ``in_image`` / ``full`` float64 [N] un-occluded
    silhouette areas inside the image / in total (pixels; 0 where not drawn); ``vis_box`` /
    ``extent`` float64 [N, 4] the boxes of the visible pixels / of the whole projected body
    (see :func:`rasterise` and :class:`Silhouettes`; NaN where none)."""

    ids: np.ndarray
    visible: np.ndarray
    in_image: np.ndarray
    full: np.ndarray
    vis_box: np.ndarray
    extent: np.ndarray


def render_view(cam_xy: np.ndarray, yaw: float, others_xy: np.ndarray,
                params: PerceptionParams, heights: np.ndarray | None = None) -> RenderResult:
    """Render the bodies standing at world points ``others_xy`` [N, 2] (NaN rows: absent),
    ``heights`` [N] metres tall (default ``params.body_height``), from a camera at ``cam_xy``
    [2] with heading ``yaw``."""
    others_xy = np.asarray(others_xy, dtype=np.float64).reshape(-1, 2)
    n = len(others_xy)
    if n >= 65535:
        raise ValueError(f"render_view draws at most 65534 bodies, got {n}")
    axis = to_camera(others_xy, np.asarray(cam_xy, dtype=np.float64), float(yaw))
    if not np.isfinite(axis).all():
        axis = np.nan_to_num(axis, nan=-1e9)
    sil = silhouettes(axis, params, heights)
    rows = sil.drawn.nonzero()[0]
    labels, vis, in_img, full, vbox = rasterise(sil, rows, params, values=rows + 1)
    ids = cv2.subtract(labels, 1, dtype=cv2.CV_32S)  # one pass: label - 1 as int32
    if len(rows) == n:  # every body drawn: the per-drawn results are the per-body ones
        return RenderResult(ids, vis.astype(np.int32), in_img, full, vbox, sil.extent)
    visible = np.zeros(n, dtype=np.int32)
    visible[rows] = vis
    in_image = np.zeros(n)
    in_image[rows] = in_img
    full_a = np.zeros(n)
    full_a[rows] = full
    vis_box = np.full((n, 4), np.nan)
    vis_box[rows] = vbox
    return RenderResult(ids, visible, in_image, full_a, vis_box, sil.extent)
