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


@functools.lru_cache(maxsize=8)
def body_model(params: PerceptionParams) -> BodyModel:
    """Return the upright cylinder of ``params`` as a mesh (cached per parameter set)."""
    mesh = trimesh.creation.cylinder(
        radius=params.body_radius, height=params.body_height, sections=params.body_sections
    )
    verts = np.asarray(mesh.vertices, dtype=np.float64).copy()
    verts[:, 2] -= verts[:, 2].min()  # stand on the ground
    edges = np.asarray(mesh.edges_unique, dtype=np.int64).copy()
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


def _to_fixed(pts_cam: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """Camera-frame points [..., 3] (depth >= near) to fixed-point pixel coordinates [..., 2]."""
    inv = params.focal_px / pts_cam[..., 0]
    pts = np.empty(pts_cam.shape[:-1] + (2,), dtype=np.float64)
    # OpenCV puts pixel centres at integer coordinates
    pts[..., 0] = (params.cx - 0.5 + pts_cam[..., 1] * inv) * _SCALE
    pts[..., 1] = (params.cy - 0.5 - (pts_cam[..., 2] - params.camera_height) * inv) * _SCALE
    return np.round(pts).astype(np.float32)


def silhouettes(axis_cam: np.ndarray, params: PerceptionParams,
                heights: np.ndarray | None = None) -> Silhouettes:
    """Project bodies standing at camera-frame ground points ``axis_cam`` [R, 2] (depth,
    lateral), ``heights`` [R] metres tall (default ``params.body_height``), with near-plane
    clipping, vectorised over bodies."""
    axis_cam = np.asarray(axis_cam, dtype=np.float64).reshape(-1, 2)
    model = body_model(params)
    verts, edges = model.vertices, model.edges
    nv = len(verts)
    r = params.body_radius
    depth = axis_cam[:, 0]
    lat = axis_cam[:, 1]
    dist = np.hypot(depth, lat)
    half = params.hfov / 2.0
    ch, sh = math.cos(half), math.sin(half)
    with np.errstate(invalid="ignore"):
        out_right = lat * ch - depth * sh > r
        out_left = -lat * ch - depth * sh > r
        drawn = (depth + r > params.near_plane) & (dist > r) & ~out_right & ~out_left
    n = len(axis_cam)
    points = np.zeros((n, nv, 2), dtype=np.float32)
    bbox = np.zeros((n, 4), dtype=np.int64)
    extent = np.full((n, 4), np.nan)
    idx = np.nonzero(drawn)[0]
    clipped: dict[int, np.ndarray] = {}
    if len(idx) == 0:
        return Silhouettes(points, clipped, drawn, dist, bbox, extent)
    scale = np.ones(len(idx)) if heights is None else (
        np.broadcast_to(np.asarray(heights, dtype=np.float64), (n,))[idx] / params.body_height)
    pc = np.empty((len(idx), nv, 3))
    pc[..., 0] = depth[idx, None] + verts[None, :, 0]
    pc[..., 1] = lat[idx, None] + verts[None, :, 1]
    pc[..., 2] = verts[None, :, 2] * scale[:, None]
    front = pc[..., 0] >= params.near_plane
    whole = front.all(axis=1)
    points[idx[whole]] = _to_fixed(pc[whole], params)
    lo = np.zeros((len(idx), 2))
    hi = np.zeros((len(idx), 2))
    if whole.any():
        lo[whole] = points[idx[whole]].min(axis=1)
        hi[whole] = points[idx[whole]].max(axis=1)
    for j in np.nonzero(~whole)[0]:
        v = pc[j]
        a, b = v[edges[:, 0]], v[edges[:, 1]]
        da = a[:, 0] - params.near_plane
        db = b[:, 0] - params.near_plane
        cross = (da * db) < 0
        t = da[cross] / (da[cross] - db[cross])
        hit = a[cross] + t[:, None] * (b[cross] - a[cross])
        hit[:, 0] = params.near_plane
        pts = _to_fixed(np.concatenate([v[front[j]], hit]), params)
        if len(pts) < 3:
            drawn[idx[j]] = False
            continue
        clipped[int(idx[j])] = pts
        lo[j], hi[j] = pts.min(axis=0), pts.max(axis=0)
    w, h = params.image_width, params.image_height
    # fixed point p encodes the continuous coordinate p / 16 + 0.5 (see _to_fixed)
    extent[idx, :2] = lo / _SCALE + 0.5
    extent[idx, 2:] = hi / _SCALE + 0.5
    extent[~drawn] = np.nan
    lo = np.floor(lo / _SCALE) - 1  # one pixel of margin for the rasteriser's edge rule
    hi = np.ceil(hi / _SCALE) + 1
    bbox[idx, 0] = np.clip(lo[:, 0], 0, w - 1)
    bbox[idx, 1] = np.clip(lo[:, 1], 0, h - 1)
    bbox[idx, 2] = np.clip(hi[:, 0], 0, w - 1)
    bbox[idx, 3] = np.clip(hi[:, 1], 0, h - 1)
    return Silhouettes(points, clipped, drawn, dist, bbox, extent)


def _image_rect(params: PerceptionParams) -> np.ndarray:
    w, h = params.image_width, params.image_height
    return (np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]],
                     dtype=np.float32) * _SCALE)


def rasterise(sil: Silhouettes, rows: np.ndarray, params: PerceptionParams,
              image: np.ndarray | None = None,
              values: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray,
                                                         np.ndarray, np.ndarray, np.ndarray]:
    """Draw the bodies ``rows`` (indices into ``sil``, all drawable) far to near into one image.

    Returns ``(labels, visible, in_image, full, vis_box)``: ``labels`` uint16 [H, W] with 0 =
    background and ``values[i]`` (distinct, 1 .. 65535; default ``i + 1``) = body ``rows[i]``;
    ``visible`` int64 [len(rows)] pixel counts; ``in_image`` and ``full`` float64 areas
    (pixels) of the un-occluded silhouettes inside the image and in total; ``vis_box`` float64
    [len(rows), 4] the (u0, v0, u1, v1) box of each body's visible pixels in continuous image
    coordinates (pixel ``i`` covers ``[i, i + 1)``; NaN where none).  With a reusable all-zero
    uint16 ``image`` buffer, the buffer is left all zero again and ``labels`` is None.
    """
    shape = (params.image_height, params.image_width)
    reuse = image is not None
    if image is None:
        image = np.zeros(shape, dtype=np.uint16)
    rows = np.asarray(rows, dtype=np.int64)
    m = len(rows)
    in_image = np.zeros(m)
    full = np.zeros(m)
    if m == 0:
        return ((None if reuse else image), np.zeros(0, dtype=np.int64), in_image, full,
                np.zeros((0, 4)))
    rect = _image_rect(params)
    vals = np.arange(1, m + 1) if values is None else np.asarray(values, dtype=np.int64)
    order = np.argsort(-sil.distance[rows], kind="stable")
    for i in order:
        hull = cv2.convexHull(sil.of(int(rows[i])))
        cv2.fillConvexPoly(image, hull.astype(np.int32), int(vals[i]), cv2.LINE_8, _SHIFT)
        full[i] = cv2.contourArea(hull)
        in_image[i] = cv2.intersectConvexConvex(hull, rect)[0]
    bb = sil.bbox[rows]
    x0, y0 = bb[:, 0].min(), bb[:, 1].min()
    x1, y1 = bb[:, 2].max() + 1, bb[:, 3].max() + 1
    roi = image[y0:y1, x0:x1]
    top = int(vals.max()) + 1
    hist = cv2.calcHist([roi], [0], None, [top], [0, top]).ravel()
    visible = hist[vals].astype(np.int64)
    # box of the visible pixels: an un-occluded body's is its silhouette box clipped to the
    # image (to the pixel edge rule); only occluded bodies are scanned
    area = _SCALE * _SCALE
    vis_box = np.full((m, 4), np.nan)
    clear = (visible > 0) & (visible >= 0.98 * in_image / area)
    ext = sil.extent[rows[clear]]
    vis_box[clear] = np.stack([np.clip(np.round(ext[:, 0]), 0, params.image_width),
                               np.clip(np.round(ext[:, 1]), 0, params.image_height),
                               np.clip(np.round(ext[:, 2]), 0, params.image_width),
                               np.clip(np.round(ext[:, 3]), 0, params.image_height)], axis=1)
    for i in np.nonzero((visible > 0) & ~clear)[0]:
        bx0, by0, bx1, by1 = bb[i]
        mask = image[by0:by1 + 1, bx0:bx1 + 1] == vals[i]
        ys = np.flatnonzero(mask.any(axis=1))
        xs = np.flatnonzero(mask.any(axis=0))
        vis_box[i] = (bx0 + xs[0], by0 + ys[0], bx0 + xs[-1] + 1, by0 + ys[-1] + 1)
    if reuse:
        roi.fill(0)
        return None, visible, in_image / area, full / area, vis_box
    return image, visible, in_image / area, full / area, vis_box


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
    axis = to_camera(others_xy, np.asarray(cam_xy, dtype=np.float64), float(yaw))
    sil = silhouettes(np.nan_to_num(axis, nan=-1e9), params, heights)
    rows = np.nonzero(sil.drawn)[0]
    if n >= 65535:
        raise ValueError(f"render_view draws at most 65534 bodies, got {n}")
    labels, vis, in_img, full, vbox = rasterise(sil, rows, params, values=rows + 1)
    ids = labels.astype(np.int32)
    ids -= 1
    visible = np.zeros(n, dtype=np.int32)
    visible[rows] = vis
    in_image = np.zeros(n)
    in_image[rows] = in_img
    full_a = np.zeros(n)
    full_a[rows] = full
    vis_box = np.full((n, 4), np.nan)
    vis_box[rows] = vbox
    return RenderResult(ids, visible, in_image, full_a, vis_box, sil.extent)
