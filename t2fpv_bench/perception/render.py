"""Instance-segmentation render of the other pedestrians as seen from an ego camera.

Every other pedestrian is a solid upright cylinder (a trimesh mesh built once per parameter
set, scaled in height to each pedestrian's body height).  Its silhouette is the convex hull of
its projected vertices; a body that crosses the
camera's near plane is first clipped against it (the clipped solid is the convex hull of the
vertices in front of the plane and the points where the mesh edges cross it), and a body whose
footprint contains the camera is not drawn (the camera is inside it: back faces are culled, as
in any rasteriser).  Bodies are filled far to near with ``cv2.fillConvexPoly`` (painter's
algorithm, sub-pixel precise), so the nearest wins.  Per body the render returns its visible
pixel count, the area of its un-occluded silhouette inside the image and the area of the whole
un-occluded silhouette (inside the image or not), from which the detector derives occlusion and
truncation at the image border, and on request the box of its visible pixels; the silhouettes
carry the box of the whole projected body (``extent``).  No static scene occluders are modelled.

Speed: the label image is uint8 while the labels fit; the visible pixels are counted (and the
boxes of occluded bodies found) from one run-length encoding of the rows of the drawn window
(a histogram over long runs of one value is slower); the image rectangle is intersected only
with silhouettes that reach its border.  The results are the same as a per-pixel histogram and
a per-body pixel scan (``tests/perception/test_render_equivalence.py``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh

from t2fpv_bench.perception.camera import to_camera
from t2fpv_bench.perception.params import PerceptionParams

#: Fixed-point sub-pixel bits of the rasteriser (1/16 pixel).
_SHIFT = 4
_SCALE = float(1 << _SHIFT)


@dataclass(frozen=True, eq=False)
class BodyModel:
    """The body mesh: vertices float64 [V, 3] (base centre at the origin, z up), edges [E, 2]."""

    vertices: np.ndarray
    edges: np.ndarray


def body_model(params: PerceptionParams) -> BodyModel:
    """Return the upright cylinder of ``params`` as a mesh (cached per body shape)."""
    return _cylinder(params.body_radius, params.body_height, params.body_sections)


@functools.lru_cache(maxsize=8)
def _cylinder(radius: float, height: float, sections: int) -> BodyModel:
    """The trimesh cylinder of ``radius`` and ``height`` with ``sections`` sides, standing on
    the ground (arrays read-only: the model is shared)."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    verts = np.asarray(mesh.vertices, dtype=np.float64).copy()
    verts[:, 2] -= verts[:, 2].min()  # stand on the ground
    edges = np.asarray(mesh.edges_unique, dtype=np.int64).copy()
    verts.setflags(write=False)
    edges.setflags(write=False)
    return BodyModel(verts, edges)


@dataclass(frozen=True, eq=False)
class Silhouettes:
    """Projected silhouette point sets of bodies, in 1/16-pixel fixed point (OpenCV convention).

    ``points[r]`` [V, 2] (float32 holding integers) are the projected mesh vertices of body
    ``r``; a body clipped by the near plane has its point set in ``clipped[r]`` instead.
    ``drawn`` is False for bodies that cannot appear (behind the near plane, outside the
    horizontal FOV, or containing the camera); ``distance`` is the camera-to-axis ground
    distance (draw order); ``bbox`` int64 [R, 4] the (x0, y0, x1, y1) pixel bounds (inclusive,
    clipped to the image) of each drawn body; ``extent`` float64 [R, 4] the (u0, v0, u1, v1)
    box of the whole projected body in continuous image coordinates (pixel ``i`` covers
    ``[i, i + 1)``; not clipped to the image; NaN where not drawn).
    """

    points: np.ndarray  # float32 [R, V, 2]
    clipped: dict[int, np.ndarray]
    drawn: np.ndarray  # bool [R]
    distance: np.ndarray  # float64 [R]
    bbox: np.ndarray  # int64 [R, 4]
    extent: np.ndarray  # float64 [R, 4]

    def of(self, r: int) -> np.ndarray:
        """Return the point set of body ``r`` (float32 [n, 2])."""
        pts = self.clipped.get(r)
        return self.points[r] if pts is None else pts


def _to_fixed(depth: np.ndarray, lat: np.ndarray, z: np.ndarray,
              params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (``depth`` >= near, ``lat``, ``z``, broadcasting to one shape
    [...]) to fixed-point pixel coordinates: ``(u, v)`` float64 [...] holding integers (stored
    as float32 in :class:`Silhouettes`)."""
    inv = params.focal_px / depth
    # OpenCV puts pixel centres at integer coordinates
    u = (params.cx - 0.5 + lat * inv) * _SCALE
    v = (params.cy - 0.5 - (z - params.camera_height) * inv) * _SCALE
    return np.round(u, out=u), np.round(v, out=v)


def _drawable(depth: np.ndarray, lat: np.ndarray, dist: np.ndarray,
              params: PerceptionParams) -> np.ndarray:
    """bool [R]: the bodies at camera-frame ``depth``, ``lat`` [R] (axis ``dist`` [R] from the
    camera) that reach past the near plane, touch the horizontal FOV and do not hold the
    camera."""
    r = params.body_radius
    half = params.hfov / 2.0
    ch, sh = math.cos(half), math.sin(half)
    with np.errstate(invalid="ignore"):
        side = np.abs(lat) * ch - depth * sh  # beyond the nearer FOV edge (either side)
        return (depth + r > params.near_plane) & (dist > r) & ~(side > r)


def _clip_near(v: np.ndarray, edges: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """The fixed-point point set float32 [n, 2] of one body's camera-frame vertices ``v``
    [V, 3] clipped by the near plane: the vertices in front of it and the points where the
    mesh ``edges`` [E, 2] cross it."""
    a, b = v[edges[:, 0]], v[edges[:, 1]]
    da = a[:, 0] - params.near_plane
    db = b[:, 0] - params.near_plane
    cross = (da * db) < 0
    t = da[cross] / (da[cross] - db[cross])
    hit = a[cross] + t[:, None] * (b[cross] - a[cross])
    hit[:, 0] = params.near_plane
    pc = np.concatenate([v[v[:, 0] >= params.near_plane], hit])
    u, w = _to_fixed(pc[:, 0], pc[:, 1], pc[:, 2], params)
    return np.stack([u, w], axis=1).astype(np.float32)


def _fixed_bounds(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Per body the (u0, v0, u1, v1) bounds float64 [m, 4] of fixed-point coordinates ``u``,
    ``v`` [m, V], as the float32 point sets hold them (rounding to float32 keeps the order,
    so the bounds of the rounded values are the rounded bounds)."""
    box = np.empty((len(u), 4), dtype=np.float32)
    np.minimum.reduce(u, axis=1, out=box[:, 0])
    np.minimum.reduce(v, axis=1, out=box[:, 1])
    np.maximum.reduce(u, axis=1, out=box[:, 2])
    np.maximum.reduce(v, axis=1, out=box[:, 3])
    return box.astype(np.float64)


@functools.lru_cache(maxsize=8)
def _pixel_limits(width: int, height: int) -> np.ndarray:
    """The largest pixel index per box column, int64 [4] (x, y, x, y; read-only)."""
    lim = np.array([width - 1, height - 1, width - 1, height - 1], dtype=np.int64)
    lim.setflags(write=False)
    return lim


def _pixel_bounds(box: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """The inclusive pixel bounds int64 [m, 4] of fixed-point point-set bounds ``box`` [m, 4]:
    one pixel of margin for the rasteriser's edge rule, clipped to the image."""
    edge = box / _SCALE
    np.floor(edge[:, :2], out=edge[:, :2])
    np.ceil(edge[:, 2:], out=edge[:, 2:])
    edge += (-1.0, -1.0, 1.0, 1.0)
    np.maximum(edge, 0, out=edge)
    return np.minimum(edge, _pixel_limits(params.image_width, params.image_height)).astype(
        np.int64)


def silhouettes(axis_cam: np.ndarray, params: PerceptionParams,
                heights: np.ndarray | None = None) -> Silhouettes:
    """Project bodies standing at camera-frame ground points ``axis_cam`` [R, 2] (depth,
    lateral), ``heights`` [R] metres tall (default ``params.body_height``), with near-plane
    clipping, vectorised over bodies."""
    axis_cam = np.asarray(axis_cam, dtype=np.float64).reshape(-1, 2)
    model = body_model(params)
    verts = model.vertices
    n, nv = len(axis_cam), len(verts)
    depth = axis_cam[:, 0]
    lat = axis_cam[:, 1]
    dist = np.hypot(depth, lat)
    drawn = _drawable(depth, lat, dist, params)
    points = np.zeros((n, nv, 2), dtype=np.float32)
    bbox = np.zeros((n, 4), dtype=np.int64)
    extent = np.full((n, 4), np.nan)
    idx = np.flatnonzero(drawn)
    clipped: dict[int, np.ndarray] = {}
    if len(idx) == 0:
        return Silhouettes(points, clipped, drawn, dist, bbox, extent)
    every = len(idx) == n  # all drawn: slices instead of gathers
    sel = slice(None) if every else idx
    vd = (depth if every else depth[idx])[:, None] + verts[:, 0]  # [m, V] vertex depth
    vl = (lat if every else lat[idx])[:, None] + verts[:, 1]  # lateral
    vz = verts[None, :, 2]  # height, [1, V] or [m, V]
    if heights is not None:
        scale = np.broadcast_to(np.asarray(heights, dtype=np.float64), (n,))[idx]
        vz = vz * (scale / params.body_height)[:, None]
    whole = (vd >= params.near_plane).all(axis=1)
    if whole.all():
        u, v = _to_fixed(vd, vl, vz, params)
        points[sel, :, 0] = u
        points[sel, :, 1] = v
        box = _fixed_bounds(u, v)
    else:
        box = np.zeros((len(idx), 4))  # fixed-point (u0, v0, u1, v1) of each point set
        if whole.any():
            u, v = _to_fixed(vd[whole], vl[whole], vz[whole] if len(vz) > 1 else vz, params)
            points[idx[whole], :, 0] = u
            points[idx[whole], :, 1] = v
            box[whole] = _fixed_bounds(u, v)
        for j in np.flatnonzero(~whole):
            pts = _clip_near(np.stack([vd[j], vl[j], vz[min(j, len(vz) - 1)]], axis=1),
                             model.edges, params)
            if len(pts) < 3:
                drawn[idx[j]] = False
                continue
            clipped[int(idx[j])] = pts
            box[j, :2], box[j, 2:] = pts.min(axis=0), pts.max(axis=0)
    # fixed point p encodes the continuous coordinate p / 16 + 0.5 (see _to_fixed)
    extent[sel] = box / _SCALE + 0.5
    bbox[sel] = _pixel_bounds(box, params)
    if not every or not whole.all():
        extent[~drawn] = np.nan
    return Silhouettes(points, clipped, drawn, dist, bbox, extent)


@functools.lru_cache(maxsize=8)
def _rect(width: int, height: int) -> np.ndarray:
    """The rectangle of a ``width`` x ``height`` image float32 [4, 2] in fixed point (pixel
    edges; read-only)."""
    rect = (np.array([[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5],
                      [-0.5, height - 0.5]], dtype=np.float32) * _SCALE)
    rect.setflags(write=False)
    return rect


def _image_rect(params: PerceptionParams) -> np.ndarray:
    """The image rectangle float32 [4, 2] in fixed point (pixel edges; cached, read-only)."""
    return _rect(params.image_width, params.image_height)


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
    full = np.empty(len(rows))
    border: list[tuple[int, np.ndarray]] = []
    rows_l, vals_l = rows.tolist(), vals.tolist()
    ext_l = sil.extent[rows].tolist()
    points, clipped = sil.points, sil.clipped
    for i in np.argsort(-sil.distance[rows], kind="stable").tolist():
        r = rows_l[i]
        pts = clipped.get(r)
        hull = cv2.convexHull(points[r] if pts is None else pts)
        cv2.fillConvexPoly(image, hull.astype(np.int32), vals_l[i], cv2.LINE_8, _SHIFT)
        full[i] = cv2.contourArea(hull)
        u0, v0, u1, v1 = ext_l[i]
        if not (u0 > 0 and v0 > 0 and u1 < w and v1 < h):
            border.append((i, hull))
    in_image = full.astype(np.float32).astype(np.float64)
    rect = _image_rect(params)
    for i, hull in border:
        in_image[i] = cv2.intersectConvexConvex(hull, rect)[0]
    return in_image, full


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

    One vectorised pass marks where a row changes label; counting pixels per label from the
    runs is cheaper than a histogram over long runs of one value.
    """
    h, w = labels.shape
    starts = np.ones((h, w), dtype=bool)  # a run starts at column 0 and at each change
    np.not_equal(labels[:, 1:], labels[:, :-1], out=starts[:, 1:])
    xy = cv2.findNonZero(starts.view(np.uint8)).reshape(-1, 2)  # (x, y), row-major
    flat = xy[:, 1].astype(np.int64) * w + xy[:, 0]
    # every row opens with a run, so a run ends where the next one starts
    length = np.empty_like(flat)
    np.subtract(flat[1:], flat[:-1], out=length[:-1])
    length[-1] = h * w - flat[-1]
    return LabelRuns(labels[xy[:, 1], xy[:, 0]].astype(np.int64), flat, length, w)


def run_boxes(runs: LabelRuns, wanted: np.ndarray) -> np.ndarray:
    """The (x0, y0, x1, y1) window pixel boxes float64 [len(wanted), 4] (``x1``, ``y1``
    exclusive) of the runs of each label in ``wanted`` [n] (distinct, each with a run)."""
    slot = np.full(max(int(runs.label.max()), int(wanted.max())) + 1, -1, dtype=np.int64)
    slot[wanted] = np.arange(len(wanted))
    k = slot[runs.label]
    sel = np.flatnonzero(k >= 0)
    sel = sel[np.argsort(k[sel], kind="stable")]  # grouped by label, row-major within
    ks = k[sel]
    first = np.flatnonzero(np.concatenate([[True], ks[1:] != ks[:-1]]))
    last = np.append(first[1:], len(sel)) - 1
    row, col = np.divmod(runs.flat[sel], runs.width)
    group = ks[first]  # the index into ``wanted`` of each group of runs
    box = np.empty((len(wanted), 4))
    box[group, 0] = np.minimum.reduceat(col, first)
    box[group, 1] = row[first]
    box[group, 2] = np.maximum.reduceat(col + runs.length[sel], first)
    box[group, 3] = row[last] + 1
    return box


def _visible_boxes(sil: Silhouettes, rows: np.ndarray, vals: np.ndarray, visible: np.ndarray,
                   in_image: np.ndarray, runs: LabelRuns, corner: tuple[int, int],
                   params: PerceptionParams) -> np.ndarray:
    """The (u0, v0, u1, v1) boxes float64 [m, 4] of the visible pixels of bodies ``rows`` [m]
    (labelled ``vals`` [m] in the window encoded by ``runs``, whose corner is at image pixel
    ``corner`` (x, y); ``visible`` [m] pixels, ``in_image`` [m] un-occluded area inside the
    image in pixels; NaN where no pixel).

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
    hidden = np.flatnonzero(seen & ~clear)
    if len(hidden):
        vis_box[hidden] = run_boxes(runs, vals[hidden]) + (corner * 2)
    return vis_box


def _draw(image: np.ndarray, sil: Silhouettes, rows: np.ndarray, vals: np.ndarray,
          params: PerceptionParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                             tuple[slice, slice]]:
    """Draw the bodies ``rows`` [m >= 1] labelled ``vals`` [m] into the all-zero ``image``;
    return ``(visible, in_image, full, vis_box)`` (see :func:`rasterise`) and ``window``, the
    (rows, columns) slices of the image that hold every drawn pixel."""
    in_image, full = _fill(image, sil, rows, vals, params)
    area = _SCALE * _SCALE
    in_image /= area
    full /= area
    # every body's pixels lie in its bbox: scan the union of the boxes
    bb = sil.bbox[rows]
    x0, y0 = bb[:, :2].min(axis=0).tolist()
    x1, y1 = bb[:, 2:].max(axis=0).tolist()
    window = (slice(y0, y1 + 1), slice(x0, x1 + 1))
    runs = label_runs(image[window])
    count = np.bincount(runs.label, weights=runs.length, minlength=int(vals.max()) + 1)
    visible = count[vals].astype(np.int64)
    vis_box = _visible_boxes(sil, rows, vals, visible, in_image, runs, (x0, y0), params)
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
    if image is None or top > np.iinfo(image.dtype).max + 1:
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
    rows = np.flatnonzero(sil.drawn)
    labels, vis, in_img, full, vbox = rasterise(sil, rows, params, values=rows + 1)
    ids = cv2.subtract(labels, 1, dtype=cv2.CV_32S)  # one pass: label - 1 as int32
    visible = np.zeros(n, dtype=np.int32)
    visible[rows] = vis
    in_image = np.zeros(n)
    in_image[rows] = in_img
    full_a = np.zeros(n)
    full_a[rows] = full
    vis_box = np.full((n, 4), np.nan)
    vis_box[rows] = vbox
    return RenderResult(ids, visible, in_image, full_a, vis_box, sil.extent)
