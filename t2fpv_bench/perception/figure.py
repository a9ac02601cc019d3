"""The picture of what one ego pedestrian sees at one frame.

Left: the instance segmentation of the other pedestrians (one colour each) with the 2D boxes of
the simulated detections (false positives in red).  Right: a top-down view around the ego
(heading up) with the field-of-view cone, the GT positions of everyone present, the detections
(crosses) and the tracks of the window whose last observed frame is this frame (when the ego is
present in all its 8 frames).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from t2fpv_bench.atomic import write_bytes_atomic
from t2fpv_bench.constants import OBS_LEN
from t2fpv_bench.errors import BenchError, RawDataError
from t2fpv_bench.perception import (
    PerceptionParams,
    perceive_images,
    perceive_windows,
    scene_headings,
)
from t2fpv_bench.perception.camera import to_camera
from t2fpv_bench.perception.detector import body_heights
from t2fpv_bench.perception.identity import values_sha256
from t2fpv_bench.perception.render import render_view, silhouettes
from t2fpv_bench.raw import RawTrajectories, natural_key

_PANEL = 480  # side of the top-down panel (pixels)
_RANGE_M = 16.0  # metres from the ego to the panel's top edge


def find_raw_file(raw_dir: Path, name: str) -> tuple[Path, str]:
    """Return ``(path, name relative to raw_dir)`` of the split file ``name``."""
    if "/" in name or os.sep in name:
        path = raw_dir / name
        if not path.is_file():
            raise RawDataError(f"raw split file {name} not found under {raw_dir}")
        return path, Path(name).as_posix()
    hits = sorted(raw_dir.glob(f"*/*/{name}"), key=lambda q: natural_key(q.as_posix()))
    if not hits:
        raise RawDataError(
            f"no raw split file named {name} under {raw_dir} (expected <fold>/<split>/{name})"
        )
    contents = {q.read_bytes() for q in hits}
    if len(contents) > 1:
        listed = ", ".join(q.relative_to(raw_dir).as_posix() for q in hits)
        raise RawDataError(f"{name} is ambiguous ({listed}): give a relative path")
    return hits[0], hits[0].relative_to(raw_dir).as_posix()


def locate(traj: RawTrajectories, ego: int, frame: int) -> tuple[int, int]:
    cols = np.nonzero(traj.ped_ids == ego)[0]
    if not len(cols):
        raise RawDataError(
            f"{traj.name}: no pedestrian {ego} (ids {traj.ped_ids.min()}..{traj.ped_ids.max()})"
        )
    rows = np.nonzero(traj.frames == frame)[0]
    if not len(rows):
        raise RawDataError(
            f"{traj.name}: no frame {frame} (frames {traj.frames.min()}..{traj.frames.max()} "
            f"step {int(np.median(np.diff(traj.frames))) if len(traj.frames) > 1 else 0})"
        )
    col, row = int(cols[0]), int(rows[0])
    if not traj.present[row, col]:
        seen = traj.frames[traj.present[:, col]]
        raise RawDataError(
            f"{traj.name}: pedestrian {ego} is not present at frame {frame} "
            f"(present at frames {seen.min()}..{seen.max()})"
        )
    return col, row


def _colour(pid: int) -> tuple[int, int, int]:
    rng = np.random.default_rng(int(pid) * 7919 + 17)
    hue = int(rng.integers(0, 180))
    hsv = np.array([[[hue, 200, 235]]], dtype=np.uint8)
    b, g, r = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def _fp_box(xy: np.ndarray, cam_xy: np.ndarray, yaw: float,
            params: PerceptionParams) -> tuple[int, int, int, int] | None:
    axis = to_camera(xy[None], cam_xy, yaw)
    sil = silhouettes(axis, params)
    if not sil.drawn[0]:
        return None
    x0, y0, x1, y1 = (int(v) for v in sil.bbox[0])
    return x0, y0, x1, y1


def render_scene(traj: RawTrajectories, ego_col: int, row: int, params: PerceptionParams,
                 seed: int, noise: Any = None) -> tuple[np.ndarray, dict[str, Any]]:
    """Return the BGR picture of what ego column ``ego_col`` sees at frame row ``row``, and a
    summary (visible pixels per pedestrian id, detections, tracks); the tracks use the Kalman
    ``noise`` (default: the fixed noise of ``params``)."""
    yaw_all = scene_headings(traj, params)
    cam = traj.xy[row, ego_col]
    yaw = float(yaw_all[row, ego_col])
    others = traj.xy[row].copy()
    others[ego_col] = np.nan
    view = render_view(cam, yaw, others, params,
                       body_heights(seed, values_sha256(traj), traj.ped_ids, params))
    img_p = perceive_images(traj, np.array([ego_col]), np.array([row]), params, seed,
                            yaw=yaw_all)
    h, w = params.image_height, params.image_width
    seg = np.full((h, w, 3), 40, dtype=np.uint8)
    seen = np.nonzero(view.visible > 0)[0]
    for c in seen:
        seg[view.ids == c] = _colour(int(traj.ped_ids[c]))
    detections: list[dict[str, Any]] = []
    for k in range(len(img_p.det_pair)):
        ped = int(img_p.det_ped[k])
        if ped >= 0:
            ys, xs = np.nonzero(view.ids == ped)
            box = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
            colour, label = (255, 255, 255), str(int(traj.ped_ids[ped]))
        else:
            fb = _fp_box(img_p.det_xy[k], cam, yaw, params)
            if fb is None:
                continue
            box, colour, label = fb, (0, 0, 255), "FP"
        label = f"{label} {img_p.det_score[k]:.2f}"
        cv2.rectangle(seg, box[:2], box[2:], colour, 1)
        cv2.putText(seg, label, (box[0], max(box[1] - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    colour, 1, cv2.LINE_AA)
        detections.append({
            "ped_id": int(traj.ped_ids[ped]) if ped >= 0 else None,
            "xy": [float(v) for v in img_p.det_xy[k]],
            "score": float(img_p.det_score[k]),
            "box": list(box),
        })
    # the window whose last observed frame is this one
    tracks: list[dict[str, Any]] = []
    start = row - (OBS_LEN - 1)
    if start >= 0 and traj.present[start:row + 1, ego_col].all():
        wp = perceive_windows(traj, np.array([[ego_col, start]]), params, seed, noise)
        for m in range(len(wp.trk_window)):
            pts = wp.trk_xy[m]
            tracks.append({"track_id": int(wp.trk_id[m]),
                           "xy": [None if np.isnan(p[0]) else [float(p[0]), float(p[1])]
                                  for p in pts]})
    panel = _top_down(traj, ego_col, row, cam, yaw, params, view.visible, img_p, tracks)
    picture = np.concatenate([seg, panel], axis=1)
    frame = int(traj.frames[row])
    cv2.putText(picture, f"{traj.name}  ego {int(traj.ped_ids[ego_col])}  frame {frame}",
                (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    summary = {
        "file": traj.name,
        "ego": int(traj.ped_ids[ego_col]),
        "frame": frame,
        "visible_pixels": {str(int(traj.ped_ids[c])): int(view.visible[c]) for c in seen},
        "detections": detections,
        "tracks": tracks,
    }
    return picture, summary


def _top_down(traj: RawTrajectories, ego_col: int, row: int, cam: np.ndarray, yaw: float,
              params: PerceptionParams, visible: np.ndarray, img_p: Any,
              tracks: list[dict[str, Any]]) -> np.ndarray:
    s = _PANEL
    panel = np.full((s, s, 3), 25, dtype=np.uint8)
    scale = (s - 40) / _RANGE_M
    origin = np.array([s / 2.0, s - 20.0])

    def to_px(xy: np.ndarray) -> tuple[int, int]:
        dl = to_camera(np.asarray(xy, dtype=np.float64), cam, yaw)
        return int(round(origin[0] + dl[1] * scale)), int(round(origin[1] - dl[0] * scale))

    for r_m in range(5, int(_RANGE_M) + 1, 5):
        cv2.circle(panel, tuple(int(v) for v in origin), int(r_m * scale), (60, 60, 60), 1)
    half = params.hfov / 2.0
    for sgn in (-1.0, 1.0):
        end = origin + 2 * s * np.array([sgn * math.sin(half), -math.cos(half)])
        cv2.line(panel, tuple(int(v) for v in origin), tuple(int(v) for v in end),
                 (0, 200, 255), 1, cv2.LINE_AA)
    rad = max(2, int(params.body_radius * scale))
    for c in np.nonzero(traj.present[row])[0]:
        p = to_px(traj.xy[row, c])
        if c == ego_col:
            continue
        colour = _colour(int(traj.ped_ids[c])) if visible[c] > 0 else (120, 120, 120)
        cv2.circle(panel, p, rad, colour, -1 if visible[c] > 0 else 1, cv2.LINE_AA)
    cv2.circle(panel, tuple(int(v) for v in origin), rad, (255, 255, 255), -1)
    for k in range(len(img_p.det_pair)):
        x, y = to_px(img_p.det_xy[k])
        colour = (0, 0, 255) if img_p.det_ped[k] < 0 else (255, 255, 255)
        cv2.drawMarker(panel, (x, y), colour, cv2.MARKER_TILTED_CROSS, 9, 1)
    for t in tracks:
        pts = [to_px(np.array(p)) for p in t["xy"] if p is not None]
        colour = (80, 255, 80)
        for a, b in zip(pts[:-1], pts[1:], strict=False):
            cv2.line(panel, a, b, colour, 1, cv2.LINE_AA)
        for q in pts:
            cv2.circle(panel, q, 2, colour, -1)
    cv2.putText(panel, "top-down (heading up): o GT  x detection  - track", (8, 18),
                cv2.FONT_HERSHEY_SIMPLEX, 0.42, (220, 220, 220), 1, cv2.LINE_AA)
    cv2.line(panel, (0, 0), (0, s - 1), (200, 200, 200), 1)
    return panel


def write_png_atomic(path: Path, image: np.ndarray) -> None:
    """Write ``image`` (BGR) as PNG at ``path`` via a temporary file and a rename."""
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise BenchError(f"{path}: could not encode the PNG")
    write_bytes_atomic(path, data.tobytes())
