"""Perception of one raw split file: ego images -> visibility -> detections -> per-window tracks.

:func:`perceive_images` renders and detects every requested (ego, frame) image once;
:func:`observe_windows` does that for the 8 observed frames of every window (each image once,
however many windows share it); :func:`track_detections` runs the tracker per window;
:func:`perceive_windows` is both.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import cv2
import numpy as np

from t2fpv_bench.constants import OBS_LEN
from t2fpv_bench.perception.camera import headings, to_camera
from t2fpv_bench.perception.detector import (
    BODY_UNIFORMS,
    DETECT_SALT,
    PAIR_UNIFORMS,
    BodyViews,
    body_heights,
    detect,
    false_positives,
    image_uniforms,
    pair_normal,
)
from t2fpv_bench.perception.identity import values_sha256
from t2fpv_bench.perception.params import PerceptionParams, step_seconds
from t2fpv_bench.perception.render import rasterise, silhouettes
from t2fpv_bench.perception.tracker import KalmanNoise, track_windows
from t2fpv_bench.raw import RawTrajectories

#: Observed frames per window.
#: Images rendered per vectorised chunk (bounds the memory of the projected vertices).
_CHUNK = 1024


@dataclass(frozen=True, eq=False)
class ImagePerception:
    """What the ego saw in each requested image ``q`` (ego column ``pair_ego[q]`` at frame row
    ``pair_row[q]``).  ``body_*``: every other pedestrian drawn in the image (possibly with 0
    visible pixels); ``det_*``: the detections, ``det_ped`` -1 for false positives; both sorted
    by image."""

    pair_ego: np.ndarray  # int64 [Q]
    pair_row: np.ndarray  # int64 [Q]
    body_pair: np.ndarray  # int64 [B]
    body_ped: np.ndarray  # int64 [B]
    body_visible: np.ndarray  # int32 [B]
    body_in_image: np.ndarray  # float64 [B]
    body_full: np.ndarray  # float64 [B]
    body_vis_box: np.ndarray  # float64 [B, 4] (see BodyViews)
    body_full_box: np.ndarray  # float64 [B, 4]
    body_height: np.ndarray  # float64 [B] the body's true height (m)
    det_pair: np.ndarray  # int64 [D]
    det_ped: np.ndarray  # int64 [D]
    det_xy: np.ndarray  # float64 [D, 2]
    det_heading: np.ndarray  # float64 [D]
    det_score: np.ndarray  # float64 [D]
    det_box: np.ndarray  # float64 [D, 4] the detector's 2D box (NaN for clutter)


@dataclass(frozen=True, eq=False)
class WindowDetections:
    """What the ego of every window saw in its 8 observed frames, before tracking (see
    :func:`observe_windows`)."""

    ego_heading: np.ndarray  # float64 [W, 8]
    vis_window: np.ndarray  # int64 [V]
    vis_ped: np.ndarray  # int64 [V]
    vis_pixels: np.ndarray  # int32 [V, 8]
    vis_in_image: np.ndarray  # float64 [V, 8] un-occluded silhouette area in the image (px)
    det_window: np.ndarray  # int64 [D] sorted
    det_step: np.ndarray  # int64 [D]
    det_xy: np.ndarray  # float64 [D, 2]
    det_ped: np.ndarray  # int64 [D] the detected pedestrian's column, -1 for false positives
    det_heading: np.ndarray  # float64 [D]
    det_score: np.ndarray  # float64 [D]

    @property
    def num_windows(self) -> int:
        """Number of windows ``W``."""
        return len(self.ego_heading)

    def select(self, windows: np.ndarray) -> WindowDetections:
        """The detections of windows ``windows`` (int64 [n], increasing indices), renumbered
        ``0 .. n - 1`` in that order."""
        windows = np.asarray(windows, dtype=np.int64)
        new = np.full(self.num_windows, -1, dtype=np.int64)
        new[windows] = np.arange(len(windows))
        v = new[self.vis_window] >= 0
        d = new[self.det_window] >= 0
        return WindowDetections(
            self.ego_heading[windows], new[self.vis_window[v]], self.vis_ped[v],
            self.vis_pixels[v], self.vis_in_image[v], new[self.det_window[d]], self.det_step[d],
            self.det_xy[d], self.det_ped[d], self.det_heading[d], self.det_score[d])


@dataclass(frozen=True, eq=False)
class WindowPerception(WindowDetections):
    """Perception of every window (see :func:`perceive_windows`): the detections of
    :class:`WindowDetections` and the tracker's confirmed tracks ``trk_*``."""

    trk_window: np.ndarray  # int64 [M]
    trk_id: np.ndarray  # int64 [M]
    trk_xy: np.ndarray  # float64 [M, 8, 2]
    trk_heading: np.ndarray  # float64 [M, 8]
    trk_score: np.ndarray  # float64 [M] track confidence (mean score of its detections)
    trk_det: np.ndarray  # int64 [M, 8] the detection (index into det_*) of each track point, -1


def scene_headings(traj: RawTrajectories, params: PerceptionParams) -> np.ndarray:
    """Heading float64 [T, P] of every pedestrian at every frame of ``traj``."""
    return headings(traj.xy, traj.present, step_seconds(traj.name), params)


def perceive_images(traj: RawTrajectories, pair_ego: np.ndarray, pair_row: np.ndarray,
                    params: PerceptionParams, seed: int,
                    yaw: np.ndarray | None = None) -> ImagePerception:
    """Render and detect the images (ego column ``pair_ego[q]``, frame row ``pair_row[q]``).

    An image whose ego is absent at that frame sees nothing.  ``yaw`` (from
    :func:`scene_headings`) may be passed to avoid recomputing it.
    """
    cv2.setNumThreads(1)
    pair_ego = np.asarray(pair_ego, dtype=np.int64)
    pair_row = np.asarray(pair_row, dtype=np.int64)
    if yaw is None:
        yaw = scene_headings(traj, params)
    present = traj.present
    xy = traj.xy
    rkey = values_sha256(traj)
    q_total = len(pair_ego)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (
        "bp", "bped", "bvis", "bin", "bfull", "bvb", "bfb", "bh", "dp", "dped", "dxy", "dhd",
        "dsc", "dbx")}
    heights = body_heights(seed, rkey, traj.ped_ids, params)
    # reused label buffer; uint8 while an image draws < 256 bodies (see rasterise)
    buf = np.zeros((params.image_height, params.image_width), dtype=np.uint8)
    for c0 in range(0, q_total, _CHUNK):
        qs = np.arange(c0, min(c0 + _CHUNK, q_total))
        eg, rw = pair_ego[qs], pair_row[qs]
        cam_ok = present[rw, eg]
        mask = present[rw] & cam_ok[:, None]
        mask[np.arange(len(qs)), eg] = False
        lq, ped = np.nonzero(mask)  # rows sorted by image, then column
        cam_xy = xy[rw, eg]
        cam_yaw = yaw[rw, eg]
        axis = to_camera(xy[rw[lq], ped], cam_xy[lq], cam_yaw[lq])
        sil = silhouettes(axis, params, heights[ped])
        n_rows = len(lq)
        visible = np.zeros(n_rows, dtype=np.int64)
        in_image = np.zeros(n_rows)
        full = np.zeros(n_rows)
        vis_box = np.full((n_rows, 4), np.nan)
        u_body = np.zeros((n_rows, BODY_UNIFORMS))
        u_pair = np.ones((len(qs), PAIR_UNIFORMS))  # u = 1: no false positive
        bounds = np.searchsorted(lq, np.arange(len(qs) + 1))
        drawn = sil.drawn
        for i in np.nonzero(cam_ok)[0]:
            a, b = bounds[i], bounds[i + 1]
            u = image_uniforms(seed, rkey, traj.ped_ids[eg[i]], traj.frames[rw[i]], b - a)
            u_pair[i] = u[:PAIR_UNIFORMS]
            u_body[a:b] = u[PAIR_UNIFORMS:].reshape(b - a, BODY_UNIFORMS)
            rows = a + np.flatnonzero(drawn[a:b])
            if len(rows):
                _, vis, inn, ful, vbox = rasterise(sil, rows, params, buf)
                visible[rows] = vis
                in_image[rows] = inn
                full[rows] = ful
                vis_box[rows] = vbox
        views = BodyViews(visible, in_image, full, vis_box, sil.extent)
        bias = pair_normal(seed, rkey, traj.ped_ids[eg[lq]], traj.ped_ids[ped])
        latent = pair_normal(seed, rkey, traj.ped_ids[eg[lq]], traj.ped_ids[ped],
                             salt=DETECT_SALT)
        det = detect(views, yaw[rw[lq], ped], cam_xy[lq], cam_yaw[lq], u_body, bias, latent,
                     params)
        found = det.detected
        fp_q, fp_xy, fp_hd, fp_sc = false_positives(u_pair, cam_xy, cam_yaw, params)
        keep_fp = cam_ok[fp_q]
        fp_q, fp_xy, fp_hd, fp_sc = fp_q[keep_fp], fp_xy[keep_fp], fp_hd[keep_fp], fp_sc[keep_fp]
        parts["bp"].append(qs[lq[drawn]])
        parts["bped"].append(ped[drawn])
        parts["bvis"].append(visible[drawn].astype(np.int32))
        parts["bin"].append(in_image[drawn])
        parts["bfull"].append(full[drawn])
        parts["bvb"].append(vis_box[drawn])
        parts["bfb"].append(sil.extent[drawn])
        parts["bh"].append(heights[ped[drawn]])
        # detections of an image: true ones in column order, their duplicates, then clutter
        dq = lq[det.dup_row]
        d_q = np.concatenate([lq[found], dq, fp_q])
        d_ped = np.concatenate([ped[found], np.full(len(dq) + len(fp_q), -1, dtype=np.int64)])
        d_xy = np.concatenate([det.xy[found], det.dup_xy, fp_xy]).reshape(-1, 2)
        d_hd = np.concatenate([det.heading[found], det.dup_heading, fp_hd])
        d_sc = np.concatenate([det.score[found], det.dup_score, fp_sc])
        d_bx = np.concatenate([det.box[found], det.dup_box,
                               np.full((len(fp_q), 4), np.nan)]).reshape(-1, 4)
        o = np.argsort(d_q, kind="stable")
        parts["dp"].append(qs[d_q[o]])
        parts["dped"].append(d_ped[o])
        parts["dxy"].append(d_xy[o])
        parts["dhd"].append(d_hd[o])
        parts["dsc"].append(d_sc[o])
        parts["dbx"].append(d_bx[o])

    def cat(key: str, dtype: type, shape: tuple[int, ...] = ()) -> np.ndarray:
        if not parts[key]:
            return np.zeros((0, *shape), dtype=dtype)
        return np.concatenate(parts[key]).astype(dtype, copy=False)

    return ImagePerception(
        pair_ego, pair_row,
        cat("bp", np.int64), cat("bped", np.int64), cat("bvis", np.int32),
        cat("bin", np.float64), cat("bfull", np.float64), cat("bvb", np.float64, (4,)),
        cat("bfb", np.float64, (4,)), cat("bh", np.float64),
        cat("dp", np.int64), cat("dped", np.int64), cat("dxy", np.float64, (2,)),
        cat("dhd", np.float64), cat("dsc", np.float64), cat("dbx", np.float64, (4,)),
    )


def perceive_windows(traj: RawTrajectories, windows: np.ndarray, params: PerceptionParams,
                     seed: int, noise: KalmanNoise | None = None) -> WindowPerception:
    """Perceive the 8 observed frames of every window of one raw split file and track them.

    :func:`observe_windows` then :func:`track_detections` with the Kalman ``noise`` (default:
    the fixed noise of ``params``).
    """
    return track_detections(observe_windows(traj, windows, params, seed), traj, params, noise)


def observe_windows(traj: RawTrajectories, windows: np.ndarray, params: PerceptionParams,
                    seed: int) -> WindowDetections:
    """Render and detect the 8 observed frames of every window of one raw split file.

    ``windows`` int64 [W, 2] rows are (ego column into ``traj.ped_ids``, start row into
    ``traj.frames``); window ``w`` observes frame rows ``start .. start + 7``.  Every needed
    (ego, frame) image is rendered and detected once.  ``vis_*`` lists every other pedestrian
    present in at least one observed frame of the window with its visible pixel count per step
    (0 where absent or hidden) and the area of its silhouette inside the image ignoring every
    other body (``vis_in_image``: the field of view alone; 0 where absent or not drawn);
    ``det_*`` are the raw detections of each window step.
    """
    windows = np.asarray(windows, dtype=np.int64).reshape(-1, 2)
    n_frames, n_peds = traj.present.shape
    ego, start = windows[:, 0], windows[:, 1]
    if len(windows) and (ego.min() < 0 or ego.max() >= n_peds or start.min() < 0
                         or start.max() + OBS_LEN > n_frames):
        raise ValueError(
            f"{traj.name}: windows must have ego column in [0, {n_peds}) and start row in "
            f"[0, {n_frames - OBS_LEN}]"
        )
    yaw = scene_headings(traj, params)
    steps = np.arange(OBS_LEN)
    rows = start[:, None] + steps[None, :]  # [W, 8]
    key = ego[:, None] * n_frames + rows
    ukey, win_pair = np.unique(key, return_inverse=True)
    win_pair = win_pair.reshape(key.shape)
    img = perceive_images(traj, ukey // n_frames, ukey % n_frames, params, seed, yaw=yaw)
    ego_heading = yaw[rows, ego[:, None]] if len(windows) else np.zeros((0, OBS_LEN))

    # other pedestrians present in any observed frame of each window
    cs = np.zeros((n_frames + 1, n_peds), dtype=np.int32)
    np.cumsum(traj.present, axis=0, out=cs[1:])
    seen = (cs[start + OBS_LEN] - cs[start]) > 0
    seen[np.arange(len(windows)), ego] = False
    vis_window, vis_ped = np.nonzero(seen)
    body_key = img.body_pair * n_peds + img.body_ped  # sorted
    look = win_pair[vis_window] * n_peds + vis_ped[:, None]  # [V, 8]
    pos = np.clip(np.searchsorted(body_key, look), 0, max(len(body_key) - 1, 0))
    hit = (body_key[pos] == look) if len(body_key) else np.zeros(look.shape, dtype=bool)
    vis_pixels = np.where(hit, img.body_visible[pos] if len(body_key) else 0, 0)
    vis_in_image = np.where(hit, img.body_in_image[pos] if len(body_key) else 0.0, 0.0)

    # detections of every window step
    d_lo = np.searchsorted(img.det_pair, win_pair, side="left")  # [W, 8]
    d_hi = np.searchsorted(img.det_pair, win_pair, side="right")
    cnt = (d_hi - d_lo).ravel()
    total = int(cnt.sum())
    flat_ws = np.repeat(np.arange(cnt.size), cnt)
    offs = np.repeat(np.cumsum(cnt) - cnt, cnt)
    src = np.repeat(d_lo.ravel(), cnt) + (np.arange(total) - offs)
    det_window = flat_ws // OBS_LEN
    det_step = flat_ws % OBS_LEN
    return WindowDetections(
        ego_heading=np.asarray(ego_heading, dtype=np.float64),
        vis_window=vis_window.astype(np.int64),
        vis_ped=vis_ped.astype(np.int64),
        vis_pixels=vis_pixels.astype(np.int32),
        vis_in_image=np.asarray(vis_in_image, dtype=np.float64).reshape(-1, OBS_LEN),
        det_window=det_window.astype(np.int64),
        det_step=det_step.astype(np.int64),
        det_xy=img.det_xy[src],
        det_ped=img.det_ped[src],
        det_heading=img.det_heading[src],
        det_score=img.det_score[src],
    )


def track_detections(dets: WindowDetections, traj: RawTrajectories, params: PerceptionParams,
                     noise: KalmanNoise | None = None) -> WindowPerception:
    """Run the tracker on every window of ``dets`` (of raw file ``traj``, with its step time
    :func:`~t2fpv_bench.perception.params.step_seconds`); ``trk_*`` are the confirmed tracks
    (NaN where a track has no point)."""
    trk = track_windows(dets.det_window, dets.det_step, dets.det_xy, dets.det_heading,
                        dets.num_windows, step_seconds(traj.name), params, OBS_LEN,
                        det_score=dets.det_score, noise=noise)
    return WindowPerception(
        **{f.name: getattr(dets, f.name) for f in fields(WindowDetections)},
        trk_window=trk.window,
        trk_id=trk.track_id,
        trk_xy=trk.xy,
        trk_heading=trk.heading,
        trk_score=trk.score,
        trk_det=trk.det_index,
    )
