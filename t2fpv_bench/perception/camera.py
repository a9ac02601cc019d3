"""The ego camera: pose from the ground-truth trajectory and the pinhole model.

Every pedestrian carries a level camera at its GT position, ``camera_height`` above the ground,
looking along its direction of travel.  The heading at a frame is the slerp midpoint (shortest
arc, t = 0.5) of the directions of the step into the frame and the step out of it, so it turns
smoothly between steps; a pedestrian that stands (speed below ``standing_speed``) keeps its
previous heading (before its first move: its first heading; a pedestrian that never moves looks
along +x).

Camera frame: ``depth`` along the viewing direction, ``lateral`` to the right of it (the ground
plane's x, y with z up: right = forward rotated by -90 degrees), ``z`` up from the ground.
Image: ``u = cx + f * lateral / depth``, ``v = cy - f * (z - camera_height) / depth``.
"""

from __future__ import annotations

import numpy as np

from t2fpv_bench.perception.params import PerceptionParams


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.hypot(v[..., 0], v[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / norm[..., None]
    return u, norm


def headings(xy: np.ndarray, present: np.ndarray, dt: float,
             params: PerceptionParams) -> np.ndarray:
    """Return the heading (yaw, radians, atan2 of the ground-plane direction) float64 [T, P].

    ``xy`` is float64 [T, P, 2] (NaN where absent), ``present`` bool [T, P]; ``dt`` the seconds
    per step.  Defined for every cell (also where absent), computed in closed form.
    """
    xy = np.asarray(xy, dtype=np.float64)
    present = np.asarray(present, dtype=bool)
    t, p = present.shape
    step = np.full((t, p, 2), np.nan)
    step[:-1] = xy[1:] - xy[:-1]
    u_out, speed = _unit(step)
    moving = (present & np.roll(present, -1, axis=0)) & (speed / dt >= params.standing_speed)
    moving[-1] = False
    u_out = np.where(moving[..., None], u_out, 0.0)
    u_in = np.zeros_like(u_out)
    u_in[1:] = u_out[:-1]
    # slerp midpoint of two unit vectors = their normalised sum (shortest arc)
    mid, mid_norm = _unit(u_in + u_out)
    has_out = moving
    has_in = np.zeros_like(moving)
    has_in[1:] = moving[:-1]
    both_ok = has_in & has_out & (mid_norm > 1e-6)
    direction = np.where(both_ok[..., None], mid, np.where(has_out[..., None], u_out, u_in))
    valid = both_ok | has_out | has_in
    yaw = np.arctan2(direction[..., 1], direction[..., 0])
    # hold the previous heading while standing; before the first move use the first heading
    steps = np.arange(t)[:, None]
    last = np.maximum.accumulate(np.where(valid, steps, -1), axis=0)
    first = np.where(valid.any(axis=0), np.argmax(valid, axis=0), 0)
    src = np.where(last >= 0, last, first[None, :])
    out = np.take_along_axis(np.where(valid, yaw, 0.0), src, axis=0)
    return np.where(valid.any(axis=0)[None, :], out, 0.0)


def to_camera(points: np.ndarray, cam_xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """World ground-plane points [..., 2] to camera (depth, lateral) [..., 2].

    ``cam_xy`` [..., 2] and ``yaw`` [...] broadcast against ``points``.
    """
    d = np.asarray(points, dtype=np.float64) - cam_xy
    c, s = np.cos(yaw), np.sin(yaw)
    depth = d[..., 0] * c + d[..., 1] * s
    lateral = d[..., 0] * s - d[..., 1] * c
    return np.stack([depth, lateral], axis=-1)


def to_world(cam: np.ndarray, cam_xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Camera (depth, lateral) [..., 2] back to world ground-plane points [..., 2]."""
    cam = np.asarray(cam, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    x = cam[..., 0] * c + cam[..., 1] * s
    y = cam[..., 0] * s - cam[..., 1] * c
    return np.stack([x, y], axis=-1) + cam_xy


def project(depth: np.ndarray, lateral: np.ndarray, z: np.ndarray,
            params: PerceptionParams) -> np.ndarray:
    """Pinhole projection of camera-frame points (``depth`` > 0) to pixel (u, v) [..., 2]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = params.focal_px / depth
        u = params.cx + lateral * inv
        v = params.cy - (z - params.camera_height) * inv
    return np.stack([u, v], axis=-1)
