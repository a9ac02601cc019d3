"""Projection of the other pedestrians' bodies into fixed-point silhouettes in the ego image.

Every other pedestrian is a solid upright cylinder (a trimesh mesh built once per parameter
set, scaled in height to each pedestrian's body height).  Its silhouette is the convex hull of
its projected vertices, in 1/16-pixel fixed point (OpenCV's sub-pixel convention); a body that
crosses the camera's near plane is first clipped against it (the clipped solid is the convex
hull of the vertices in front of the plane and the points where the mesh edges cross it), and
a body whose footprint contains the camera is not drawn (the camera is inside it: back faces
are culled, as in any rasteriser).  :mod:`t2fpv_bench.perception.render` fills the
silhouettes.

Speed: what depends on the parameters alone (the mesh columns, the principal point, the FOV
edge) is computed once per parameter set; all whole bodies are projected in one vectorised
pass (u and v in one array); only bodies crossing the near plane are clipped one by one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import trimesh

from t2fpv_bench.perception.params import PerceptionParams

__all__ = ["SCALE", "SHIFT", "BodyModel", "Silhouettes", "body_model", "silhouettes"]

#: Fixed-point sub-pixel bits of the rasteriser (1/16 pixel), and fixed-point units per pixel.
SHIFT = 4
SCALE = float(1 << SHIFT)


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


@dataclass(frozen=True, eq=False)
class _Constants:
    """What the render derives from a parameter set alone (arrays read-only).

    ``vx``, ``vy`` float64 [V]: the mesh vertices' offsets from the body axis (depth,
    lateral); ``vz`` [V] their heights and ``rise`` [V] = ``camera_height - vz`` (how far a
    default-height vertex lies below the camera); ``front`` the smallest ``vx`` (a body lies
    wholly in front of the near plane when its axis depth plus ``front`` does: rounding is
    monotone); ``centre`` float64 [2, 1, 1] the principal point in OpenCV pixel coordinates
    (``cx - 0.5``, ``cy - 0.5``); ``margin`` float64 [4] the box margin of the rasteriser's
    edge rule; ``limits`` float64 [4] the largest pixel index per box column; ``cos_half``,
    ``sin_half`` of half the horizontal FOV.
    """

    model: BodyModel
    vx: np.ndarray
    vy: np.ndarray
    vz: np.ndarray
    rise: np.ndarray
    front: float
    centre: np.ndarray
    margin: np.ndarray
    limits: np.ndarray
    cos_half: float
    sin_half: float


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=8)
def _constants_of(params: PerceptionParams) -> _Constants:
    """The :class:`_Constants` of ``params`` (cached by value)."""
    model = body_model(params)
    verts = model.vertices
    w, h = params.image_width, params.image_height
    half = params.hfov / 2.0
    return _Constants(
        model, _read_only(verts[:, 0]), _read_only(verts[:, 1]), _read_only(verts[:, 2]),
        _read_only(params.camera_height - verts[:, 2]), float(verts[:, 0].min()),
        _read_only([[[params.cx - 0.5]], [[params.cy - 0.5]]]), _read_only([-1.0, -1.0, 1.0, 1.0]),
        _read_only([w - 1, h - 1, w - 1, h - 1]), math.cos(half), math.sin(half))


_last: tuple[PerceptionParams | None, _Constants | None] = (None, None)


def _constants(params: PerceptionParams) -> _Constants:
    """The :class:`_Constants` of ``params``: the last parameter object's without hashing
    it again (a frozen dataclass hashes all its fields), else from :func:`_constants_of`."""
    global _last
    last = _last
    if last[0] is params:
        return last[1]
    consts = _constants_of(params)
    _last = (params, consts)
    return consts


def _to_fixed(depth: np.ndarray, lat: np.ndarray, z: np.ndarray,
              params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (``depth`` >= near, ``lat``, ``z``, broadcasting to one shape
    [...]) to fixed-point pixel coordinates: ``(u, v)`` float64 [...] holding integers (stored
    as float32 in :class:`Silhouettes`)."""
    inv = params.focal_px / depth
    # OpenCV puts pixel centres at integer coordinates
    u = (params.cx - 0.5 + lat * inv) * SCALE
    v = (params.cy - 0.5 - (z - params.camera_height) * inv) * SCALE
    return np.round(u, out=u), np.round(v, out=v)


def _project(depth: np.ndarray, lat: np.ndarray, rise: np.ndarray, params: PerceptionParams,
             c: _Constants) -> tuple[np.ndarray, np.ndarray]:
    """The fixed-point point sets float32 [m, V, 2] of whole bodies (every vertex in front of
    the near plane) at axis ``depth``, ``lat`` [m], their vertices ``rise`` [V] or [m, V]
    below the camera, and their (u0, v0, u1, v1) bounds float64 [m, 4]: :func:`_to_fixed`
    with u and v in one array (``v`` as ``cy' + rise * inv``, the same floats as
    ``cy' - (z - camera_height) * inv``)."""
    m, nv = len(depth), len(c.vx)
    inv = params.focal_px / (depth[:, None] + c.vx)
    uv = np.empty((2, m, nv))
    np.add(lat[:, None], c.vy, out=uv[0])
    uv[1] = rise
    uv *= inv
    uv += c.centre
    uv *= SCALE
    np.round(uv, out=uv)
    points = np.empty((m, nv, 2), dtype=np.float32)
    points[..., 0] = uv[0]
    points[..., 1] = uv[1]
    # the bounds as the float32 point sets hold them (rounding to float32 keeps the order)
    box = np.empty((4, m), dtype=np.float32)
    np.minimum.reduce(uv, axis=2, out=box[:2])
    np.maximum.reduce(uv, axis=2, out=box[2:])
    return points, box.T.astype(np.float64)


def _drawable(depth: np.ndarray, lat: np.ndarray, dist: np.ndarray,
              params: PerceptionParams, c: _Constants) -> np.ndarray:
    """bool [R]: the bodies at camera-frame ``depth``, ``lat`` [R] (axis ``dist`` [R] from the
    camera) that reach past the near plane, touch the horizontal FOV and do not hold the
    camera."""
    r = params.body_radius
    with np.errstate(invalid="ignore"):
        side = np.abs(lat) * c.cos_half - depth * c.sin_half  # beyond the nearer FOV edge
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


def _pixel_bounds(edge: np.ndarray, c: _Constants) -> np.ndarray:
    """The inclusive pixel bounds int64 [m, 4] of point-set bounds ``edge`` [m, 4] in pixels
    (fixed point / 16; overwritten): one pixel of margin for the rasteriser's edge rule,
    clipped to the image."""
    np.floor(edge[:, :2], out=edge[:, :2])
    np.ceil(edge[:, 2:], out=edge[:, 2:])
    edge += c.margin
    np.maximum(edge, 0, out=edge)
    np.minimum(edge, c.limits, out=edge)
    return edge.astype(np.int64)


def silhouettes(axis_cam: np.ndarray, params: PerceptionParams,
                heights: np.ndarray | None = None) -> Silhouettes:
    """Project bodies standing at camera-frame ground points ``axis_cam`` [R, 2] (depth,
    lateral), ``heights`` [R] metres tall (default ``params.body_height``), with near-plane
    clipping, vectorised over bodies."""
    axis_cam = np.asarray(axis_cam, dtype=np.float64).reshape(-1, 2)
    c = _constants(params)
    n, nv = len(axis_cam), len(c.vx)
    depth = axis_cam[:, 0]
    lat = axis_cam[:, 1]
    dist = np.hypot(depth, lat)
    drawn = _drawable(depth, lat, dist, params, c)
    idx = drawn.nonzero()[0]
    clipped: dict[int, np.ndarray] = {}
    if len(idx) == 0:
        return Silhouettes(np.zeros((n, nv, 2), dtype=np.float32), clipped, drawn, dist,
                           np.zeros((n, 4), dtype=np.int64), np.full((n, 4), np.nan))
    every = len(idx) == n  # all drawn: no gathers
    d, lt = (depth, lat) if every else (depth[idx], lat[idx])
    if heights is None:
        vz, rise = c.vz[None], c.rise
    else:
        scale = np.broadcast_to(np.asarray(heights, dtype=np.float64), (n,))[idx]
        vz = c.vz * (scale / params.body_height)[:, None]
        rise = params.camera_height - vz
    whole = d + c.front >= params.near_plane
    dropped = False  # a clipped body with no area left
    if every and whole.all():  # the common case: every body drawn, none clipped
        points, edge = _project(d, lt, rise, params, c)
    else:
        points = np.zeros((n, nv, 2), dtype=np.float32)
        edge = np.zeros((len(idx), 4))  # fixed-point (u0, v0, u1, v1) of each point set
        if whole.any():
            rs = rise[whole] if rise.ndim > 1 else rise
            points[idx[whole]], edge[whole] = _project(d[whole], lt[whole], rs, params, c)
        for j in np.flatnonzero(~whole):
            vd, vl = d[j] + c.vx, lt[j] + c.vy
            pts = _clip_near(np.stack([vd, vl, vz[min(j, len(vz) - 1)]], axis=1),
                             c.model.edges, params)
            if len(pts) < 3:
                drawn[idx[j]] = False
                dropped = True
                continue
            clipped[int(idx[j])] = pts
            edge[j, :2], edge[j, 2:] = pts.min(axis=0), pts.max(axis=0)
    # fixed point p encodes the continuous coordinate p / 16 + 0.5 (see _to_fixed)
    edge /= SCALE
    ext = edge + 0.5
    box = _pixel_bounds(edge, c)
    if every:
        extent, bbox = ext, box
    else:
        extent = np.full((n, 4), np.nan)
        bbox = np.zeros((n, 4), dtype=np.int64)
        extent[idx], bbox[idx] = ext, box
    if dropped:
        extent[~drawn] = np.nan
    return Silhouettes(points, clipped, drawn, dist, bbox, extent)
