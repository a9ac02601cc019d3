"""The fast render path equals a straightforward reference render, byte for byte.

The reference below is the plain algorithm the render implements (one body at a time: project
its mesh vertices to 1/16-pixel fixed point, clip at the near plane, fill the convex hull far to
near into a uint16 label image, count each label over the whole image, intersect every hull
with the image rectangle, take an occluded body's visible box from a scan of its pixels and an
un-occluded body's from its silhouette box).  :mod:`t2fpv_bench.perception.render` computes the
same with a uint8 label image, run-length encoded rows, bounds-only rectangle tests and
vectorised projection; these tests compare every output on random scenes with occlusion,
truncation at the image border, bodies crossing the near plane or holding the camera, far and
tiny bodies, absent (NaN) bodies and more bodies than a uint8 label holds.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from t2fpv_bench.perception import PerceptionParams
from t2fpv_bench.perception.camera import to_camera
from t2fpv_bench.perception.render import (
    body_model,
    label_runs,
    rasterise,
    render_view,
    silhouettes,
)

P = PerceptionParams()
SUB = 16.0  # fixed-point units per pixel


# --- the reference ----------------------------------------------------------------------


def ref_fixed(pc: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """Camera-frame points [k, 3] to fixed-point pixel coordinates float32 [k, 2]."""
    inv = params.focal_px / pc[:, 0]
    u = (params.cx - 0.5 + pc[:, 1] * inv) * SUB
    v = (params.cy - 0.5 - (pc[:, 2] - params.camera_height) * inv) * SUB
    return np.round(np.stack([u, v], axis=1)).astype(np.float32)


def ref_point_set(depth: float, lat: float, height: float | None,
                  params: PerceptionParams) -> np.ndarray | None:
    """The fixed-point point set float32 [n, 2] of one body, None where it is not drawn."""
    model = body_model(params)
    r = params.body_radius
    half = params.hfov / 2.0
    ch, sh = math.cos(half), math.sin(half)
    dist = np.hypot(np.float64(depth), np.float64(lat))
    out_right = lat * ch - depth * sh > r
    out_left = -lat * ch - depth * sh > r
    if not (depth + r > params.near_plane and dist > r) or out_right or out_left:
        return None
    pc = model.vertices.copy()
    pc[:, 0] = depth + model.vertices[:, 0]
    pc[:, 1] = lat + model.vertices[:, 1]
    if height is not None:
        pc[:, 2] = model.vertices[:, 2] * (height / params.body_height)
    front = pc[:, 0] >= params.near_plane
    if front.all():
        return ref_fixed(pc, params)
    hits = []
    for i, j in model.edges:
        a, b = pc[i], pc[j]
        da, db = a[0] - params.near_plane, b[0] - params.near_plane
        if da * db < 0:
            t = da / (da - db)
            hit = a + t * (b - a)
            hit[0] = params.near_plane
            hits.append(hit)
    pts = ref_fixed(np.concatenate([pc[front], np.reshape(hits, (-1, 3))]), params)
    return pts if len(pts) >= 3 else None


def ref_extent(pts: np.ndarray) -> np.ndarray:
    """The (u0, v0, u1, v1) continuous image box float64 [4] of a fixed-point point set."""
    lo, hi = pts.min(axis=0).astype(np.float64), pts.max(axis=0).astype(np.float64)
    return np.concatenate([lo / SUB + 0.5, hi / SUB + 0.5])


def ref_bbox(pts: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """Inclusive pixel bounds int64 [4] of a point set, one pixel of margin, in the image."""
    lo, hi = pts.min(axis=0).astype(np.float64), pts.max(axis=0).astype(np.float64)
    w, h = params.image_width, params.image_height
    x0, y0 = np.floor(lo / SUB) - 1
    x1, y1 = np.ceil(hi / SUB) + 1
    return np.array([np.clip(x0, 0, w - 1), np.clip(y0, 0, h - 1),
                     np.clip(x1, 0, w - 1), np.clip(y1, 0, h - 1)], dtype=np.int64)


def ref_raster(sets: list[np.ndarray], dist: np.ndarray, values: np.ndarray,
               params: PerceptionParams) -> tuple[np.ndarray, ...]:
    """Fill the point sets [m] far to near with ``values`` [m] into a uint16 image; return
    ``(labels, visible, in_image, full, vis_box)`` as :func:`rasterise` defines them."""
    w, h = params.image_width, params.image_height
    image = np.zeros((h, w), dtype=np.uint16)
    m = len(sets)
    rect = (np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]],
                     dtype=np.float32) * SUB)
    in_image, full = np.zeros(m), np.zeros(m)
    for i in np.argsort(-dist, kind="stable"):
        hull = cv2.convexHull(sets[i])
        cv2.fillConvexPoly(image, hull.astype(np.int32), int(values[i]), cv2.LINE_8, 4)
        full[i] = cv2.contourArea(hull)
        in_image[i] = cv2.intersectConvexConvex(hull, rect)[0]
    in_image, full = in_image / SUB**2, full / SUB**2
    visible = np.array([np.count_nonzero(image == v) for v in values], dtype=np.int64)
    vis_box = np.full((m, 4), np.nan)
    for i in range(m):
        if visible[i] == 0:
            continue
        if visible[i] >= 0.98 * in_image[i]:  # un-occluded: the silhouette box
            e = np.round(ref_extent(sets[i]))
            vis_box[i] = [np.clip(e[0], 0, w), np.clip(e[1], 0, h), np.clip(e[2], 0, w),
                          np.clip(e[3], 0, h)]
        else:
            ys, xs = np.nonzero(image == values[i])
            vis_box[i] = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
    return image, visible, in_image, full, vis_box


def ref_render(cam_xy: np.ndarray, yaw: float, others_xy: np.ndarray,
               params: PerceptionParams, heights: np.ndarray | None) -> dict[str, np.ndarray]:
    """The reference :func:`render_view`: its fields by name."""
    n = len(others_xy)
    axis = np.nan_to_num(to_camera(others_xy, cam_xy, yaw), nan=-1e9)
    sets = [ref_point_set(d, lat, None if heights is None else heights[i], params)
            for i, (d, lat) in enumerate(axis.tolist())]
    rows = np.array([i for i, s in enumerate(sets) if s is not None], dtype=np.int64)
    drawn_sets = [sets[i] for i in rows]
    dist = np.hypot(axis[:, 0], axis[:, 1])
    labels, vis, in_img, full, vbox = ref_raster(drawn_sets, dist[rows], rows + 1, params)
    extent = np.full((n, 4), np.nan)
    for i in rows:
        extent[i] = ref_extent(sets[i])
    out = {"ids": labels.astype(np.int32) - 1, "visible": np.zeros(n, dtype=np.int32),
           "in_image": np.zeros(n), "full": np.zeros(n), "vis_box": np.full((n, 4), np.nan),
           "extent": extent}
    out["visible"][rows] = vis
    out["in_image"][rows] = in_img
    out["full"][rows] = full
    out["vis_box"][rows] = vbox
    return out


# --- scenes -----------------------------------------------------------------------------


def scene(seed: int) -> tuple[PerceptionParams, np.ndarray, float, np.ndarray,
                              np.ndarray | None]:
    """A random scene ``(params, cam_xy, yaw, others_xy [N, 2], heights [N] or None)``."""
    rng = np.random.default_rng(seed)
    params = P
    if seed % 5 == 4:  # other image sizes, meshes and near planes
        params = dataclasses.replace(
            P, image_width=int(rng.integers(40, 700)), image_height=int(rng.integers(40, 500)),
            body_sections=int(rng.integers(3, 25)), near_plane=float(rng.uniform(0.05, 0.5)))
    if seed % 10 == 9:  # a large image: areas beyond float32's exact integers
        params = dataclasses.replace(P, image_width=1600, image_height=1200, focal_px=900.0)
    n = int(rng.integers(1, 60))
    kind = seed % 4
    if kind == 0:  # a crowd ahead: occlusion
        depth, lat = rng.uniform(0.5, 10.0, n), rng.uniform(-2.0, 2.0, n)
    elif kind == 1:  # around the camera: near-plane crossings, the camera inside a body
        depth, lat = rng.uniform(-0.6, 1.5, n), rng.uniform(-1.0, 1.0, n)
    elif kind == 2:  # along the FOV edges: truncation at the image border
        depth = rng.uniform(0.3, 15.0, n)
        side = rng.choice([-1.0, 1.0], n)
        lat = side * np.tan(params.hfov / 2) * depth + rng.normal(0.0, 0.3, n)
    else:  # far, tiny, behind and absent bodies
        depth = np.where(rng.random(n) < 0.5, rng.uniform(-5.0, 30.0, n),
                         rng.uniform(30.0, 3000.0, n))
        lat = rng.uniform(-1.0, 1.0, n) * depth
    xy = np.stack([depth, -lat], axis=1)  # camera at the origin looking along +x
    if kind == 3:
        xy[rng.random(n) < 0.15] = np.nan
    cam, yaw = np.zeros(2), 0.0
    if seed % 3 == 1:  # a moved and turned camera
        cam, yaw = rng.normal(size=2) * 5.0, float(rng.uniform(-np.pi, np.pi))
        c, s = math.cos(yaw), math.sin(yaw)
        xy = xy @ np.array([[c, s], [-s, c]]) + cam
    heights = None if seed % 2 else rng.uniform(1.45, 1.95, n)
    return params, cam, yaw, xy, heights


def assert_bytes_equal(new: np.ndarray, ref: np.ndarray, what: str) -> None:
    new, ref = np.ascontiguousarray(new), np.ascontiguousarray(ref)
    assert new.dtype == ref.dtype and new.shape == ref.shape, what
    if new.tobytes() != ref.tobytes():
        bad = np.flatnonzero((new.view(np.uint8) != ref.view(np.uint8)).reshape(len(new), -1)
                             .any(axis=1))
        pytest.fail(f"{what}: rows {bad[:5].tolist()} differ: {new[bad[:2]]} vs {ref[bad[:2]]}")


# --- the comparisons --------------------------------------------------------------------


@pytest.mark.parametrize("block", range(8))
def test_render_view_equals_the_reference(block: int) -> None:
    for seed in range(block * 40, block * 40 + 40):
        params, cam, yaw, xy, heights = scene(seed)
        new = render_view(cam, yaw, xy, params, heights)
        ref = ref_render(cam, yaw, xy, params, heights)
        for name, want in ref.items():
            assert_bytes_equal(getattr(new, name), want, f"seed {seed} {name}")


def test_the_scenes_exercise_occlusion_truncation_and_clipping() -> None:
    occluded = truncated = clipped = hidden = 0
    for seed in range(160):
        params, cam, yaw, xy, heights = scene(seed)
        r = render_view(cam, yaw, xy, params, heights)
        axis = np.nan_to_num(to_camera(xy, cam, yaw), nan=-1e9)
        drawn = r.in_image > 0
        occluded += int(((r.visible > 0) & (r.visible < 0.98 * r.in_image)).sum())
        hidden += int((drawn & (r.visible == 0)).sum())
        truncated += int((drawn & (r.in_image < r.full)).sum())
        clipped += len(silhouettes(axis, params, heights).clipped)
    assert min(occluded, truncated, clipped, hidden) >= 20


def test_silhouettes_equal_the_reference() -> None:
    for seed in range(0, 200, 3):
        params, cam, yaw, xy, heights = scene(seed)
        axis = np.nan_to_num(to_camera(xy, cam, yaw), nan=-1e9)
        sil = silhouettes(axis, params, heights)
        for i, (d, lat) in enumerate(axis.tolist()):
            pts = ref_point_set(d, lat, None if heights is None else heights[i], params)
            assert sil.drawn[i] == (pts is not None), f"seed {seed} body {i}"
            if pts is None:
                assert np.isnan(sil.extent[i]).all()
                continue
            assert_bytes_equal(sil.of(i), pts, f"seed {seed} body {i} points")
            crosses = (d + body_model(params).vertices[:, 0] < params.near_plane).any()
            assert (i in sil.clipped) == crosses, f"seed {seed} body {i} clipped"
            assert_bytes_equal(sil.extent[i], ref_extent(pts), f"seed {seed} body {i} extent")
            assert_bytes_equal(sil.bbox[i], ref_bbox(pts, params), f"seed {seed} body {i} bbox")
        assert_bytes_equal(sil.distance, np.hypot(axis[:, 0], axis[:, 1]), f"seed {seed}")


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_rasterise_into_a_reused_buffer_equals_the_reference(dtype: type) -> None:
    buf = np.zeros((P.image_height, P.image_width), dtype=dtype)
    for seed in range(0, 120, 4):  # default params only: the buffer has their size
        _, cam, yaw, xy, heights = scene(seed)
        axis = np.nan_to_num(to_camera(xy, cam, yaw), nan=-1e9)
        sil = silhouettes(axis, P, heights)
        rows = np.flatnonzero(sil.drawn)
        labels, *got = rasterise(sil, rows, P, buf)
        assert labels is None and not buf.any()
        _, *want = ref_raster([sil.of(int(r)) for r in rows], sil.distance[rows],
                              np.arange(1, len(rows) + 1), P)
        for name, a, b in zip(("visible", "in_image", "full", "vis_box"), got, want,
                              strict=True):
            assert_bytes_equal(a, b, f"seed {seed} {name}")


def test_more_bodies_than_a_uint8_label_holds() -> None:
    rng = np.random.default_rng(7)
    n = 400
    depth = rng.uniform(5.0, 80.0, n)  # many small bodies, most of them seen
    xy = np.stack([depth, depth * rng.uniform(-0.7, 0.7, n)], axis=1)
    new = render_view(np.zeros(2), 0.0, xy, P)
    ref = ref_render(np.zeros(2), 0.0, xy, P, None)
    assert (new.visible[255:] > 0).sum() >= 3  # labels beyond 255 are really seen
    for name, want in ref.items():
        assert_bytes_equal(getattr(new, name), want, name)
    buf = np.zeros((P.image_height, P.image_width), dtype=np.uint8)
    sil = silhouettes(to_camera(xy, np.zeros(2), 0.0), P)
    rows = np.flatnonzero(sil.drawn)
    assert len(rows) > 255
    _, vis, *_ = rasterise(sil, rows, P, buf)  # falls back to a uint16 image
    assert not buf.any()
    assert_bytes_equal(vis, ref["visible"][rows].astype(np.int64), "visible")


def test_a_box_edge_at_minus_zero_is_kept() -> None:
    # an un-occluded body whose silhouette starts less than half a pixel left of the image:
    # its box edge rounds to -0.0, which the built dataset stores
    edge = math.tan(P.hfov / 2)
    minus_zero = 0
    for lat in np.linspace(-edge * 8.0 - 0.4, -edge * 8.0 + 0.4, 161):
        xy = np.array([[8.0, -lat]])
        new = render_view(np.zeros(2), 0.0, xy, P)
        ref = ref_render(np.zeros(2), 0.0, xy, P, None)
        assert_bytes_equal(new.vis_box, ref["vis_box"], f"lateral {lat}")
        minus_zero += int(np.signbit(ref["vis_box"][0, 0]) and ref["vis_box"][0, 0] == 0)
    assert minus_zero > 0


def test_label_runs_cover_the_window() -> None:
    rng = np.random.default_rng(3)
    for dtype in (np.uint8, np.uint16):
        for h, w in [(1, 1), (1, 7), (6, 1), (13, 17)]:
            labels = rng.integers(0, 3, (h, w)).astype(dtype)
            runs = label_runs(labels)
            flat = labels.ravel()
            rebuilt = np.repeat(runs.label, runs.length)
            np.testing.assert_array_equal(rebuilt, flat)
            assert (runs.length > 0).all() and runs.flat[0] == 0
            # a run never crosses a row end
            assert ((runs.flat % w) + runs.length <= w).all()
