"""Simulated monocular 3D pedestrian detector on the rendered instance image.

The detector sees, per body drawn in an ego image, what a 2D/3D box head would see: the box of
the body's visible pixels, the box of its whole (amodal) silhouette, and its visible, un-occluded
and whole areas (:class:`BodyViews`).  From them it derives, per body (every parameter is in
:class:`~t2fpv_bench.perception.params.PerceptionParams`, with its real-world cause):

* a **confidence score** ``sigmoid(score_bias + score_size * log(h_vis / score_ref_px)
  - score_occlusion * occlusion - score_truncation * truncation + noise)`` with ``h_vis`` the
  visible box height, ``occlusion = 1 - visible / in_image`` and ``truncation = 1 - in_image /
  full`` (the part of the silhouette cut off by the image border).  The noise is a standard
  normal "detectability" an ego keeps for one pedestrian (share ``score_pair_share`` of its
  variance: contrast, clothing and pose make a detector miss a given person consistently) plus
  a per-image draw.  A body is reported when its score reaches ``score_threshold`` and it has
  at least ``min_pixels`` visible pixels;
* **depth from apparent size**: the detector assumes every person is ``prior_height`` tall, so
  the depth of the body's front is ``focal_px * prior_height / h``, with ``h`` the visible box
  height completed by a share ``amodal_completion`` of what occlusion or the image border cut
  off (a detector guesses part of a hidden body).  A person taller than the prior looks too
  close to every ego; a truncated or occluded body (a shrunken box) looks too far, which gives
  the close-range bias where the feet leave the image (below about 2.4 m for the 1.6 m camera);
* a **distance-dependent depth bias**: the log depth is pulled toward ``log(depth_center)`` by a
  share ``depth_shrink`` (a learned depth regressor regresses toward the depths it was trained
  on: near people too far, far people too near, a few % of the distance);
* **multiplicative depth noise**: ``exp(depth_pair_sigma * b + sigma_frame * z)`` with ``b`` a
  standard normal an ego keeps for one pedestrian (pose and clothing mislead the size cue
  consistently) and ``z`` drawn per image, ``sigma_frame = hypot(depth_jitter_rel,
  box_px_sigma / h)`` (the box edges jitter by a few pixels, which matters more for small
  boxes);
* the **bearing** from the box centre: the visible box centre moved a share
  ``amodal_completion`` toward the whole silhouette's centre, plus ``bearing_px_sigma`` pixels
  of noise; the position is the point at the estimated depth on that viewing ray, so the depth
  error lies along the ray and the bearing error stays small off-axis;
* the heading: the GT heading plus Gaussian noise, reversed with ``heading_flip_prob``
  (front/back confusion of a 3D box).

False positives: each image adds a Poisson number (mean ``false_positive_rate``, at most
``FP_SLOTS``) of low-score clutter detections, uniform in the horizontal FOV at depths 1 m ..
``false_positive_max_depth`` with a uniform heading and a score uniform between
``score_threshold`` and ``false_positive_max_score``; and a partly occluded, detected body gets a
duplicate with probability ``duplicate_rate * occlusion`` (a second box on its visible part at
an occlusion boundary), at a depth off by up to ``duplicate_depth_rel`` of the distance and
with its score times ``duplicate_score_factor``.

Randomness: every (ego, frame) image has its own generator, seeded from
``SeedSequence([seed, values sha256 of the raw file, ego id, frame id])`` (the canonical hash of
its parsed values, :func:`~t2fpv_bench.perception.identity.values_sha256`, so the file's
formatting does not matter).  One call draws the image's uniforms in a fixed layout
(``PAIR_UNIFORMS`` for the false positives, then ``BODY_UNIFORMS`` per other pedestrian present
in the frame, in column order), so the result of an image depends only on that key and the
scene, never on which windows, workers or order asked for it.  The per-(ego, pedestrian) depth
bias and detectability and the per-pedestrian body height are standard normals computed by a
counter-based hash (splitmix64) of ``(seed, values sha256, ego id, pedestrian id)`` (with a
different salt each; the height uses ego id -1, so every ego sees the same body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri
from scipy.stats import poisson

from t2fpv_bench.perception.camera import to_world
from t2fpv_bench.perception.params import PerceptionParams

#: Most false positives one image can hold.
FP_SLOTS = 4
#: Uniforms per false-positive slot: depth, bearing, heading, score.
_FP_UNIFORMS = 4
#: Uniforms drawn per image before the per-body block: FP count, then FP slots.
PAIR_UNIFORMS = 1 + FP_SLOTS * _FP_UNIFORMS
#: Uniforms per other pedestrian: score noise, depth noise, bearing noise, heading noise, flip,
#: duplicate, duplicate depth offset.
BODY_UNIFORMS = 7

_MASK64 = (1 << 64) - 1
#: :func:`pair_normal` salt of the per-(ego, pedestrian) detectability.
DETECT_SALT = 0x5EED_DE7EC7


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(_MASK64)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def pair_normal(seed: int, sha256: str, ego_id: np.ndarray, ped_id: np.ndarray,
                salt: int = 0) -> np.ndarray:
    """Standard normal per (ego id, pedestrian id), a pure function of the key (vectorised).

    Different ``salt`` values give independent normals for the same key (0: the depth bias,
    :data:`DETECT_SALT`: the detectability).
    """
    base = _splitmix64(np.array([(int(sha256[:16], 16) ^ (int(seed) & _MASK64))],
                                dtype=np.uint64))
    if salt:
        base = _splitmix64(base ^ np.uint64(int(salt) & _MASK64))
    base = base[0]
    with np.errstate(over="ignore"):
        e = np.asarray(ego_id).astype(np.int64).astype(np.uint64)
        p = np.asarray(ped_id).astype(np.int64).astype(np.uint64)
        h = _splitmix64(_splitmix64(e ^ base) ^ p)
    u = ((h >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)
    return ndtri(u)


def image_rng(seed: int, sha256: str, ego_id: int, frame_id: int) -> np.random.Generator:
    """Return the generator of one (ego, frame) image (see the module docstring)."""
    key = [int(seed) & _MASK64, int(sha256, 16), int(ego_id) & _MASK64, int(frame_id) & _MASK64]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))


def image_uniforms(seed: int, sha256: str, ego_id: int, frame_id: int,
                   n_bodies: int) -> np.ndarray:
    """Return the uniforms of one image: ``PAIR_UNIFORMS + BODY_UNIFORMS * n_bodies`` values."""
    return image_rng(seed, sha256, ego_id, frame_id).random(
        PAIR_UNIFORMS + BODY_UNIFORMS * n_bodies
    )


#: :func:`pair_normal` salt of the per-pedestrian body height.
HEIGHT_SALT = 0x7A11_B0D7


def body_heights(seed: int, sha256: str, ped_id: np.ndarray,
                 params: PerceptionParams) -> np.ndarray:
    """Body height (m) float64 [P] of each pedestrian id: one per pedestrian, shared by every
    ego and frame, ``body_height + body_height_sd * z`` clipped to ``body_height_range``."""
    ped_id = np.asarray(ped_id)
    z = pair_normal(seed, sha256, np.full(ped_id.shape, -1), ped_id, salt=HEIGHT_SALT)
    lo, hi = params.body_height_range
    return np.clip(params.body_height + params.body_height_sd * z, lo, hi)


@dataclass(frozen=True, eq=False)
class BodyViews:
    """What the render shows the detector of each body row (pixels, continuous image
    coordinates: pixel ``i`` covers ``[i, i + 1)``).

    ``vis_box`` and ``full_box`` are ``(u0, v0, u1, v1)``: the box of the visible pixels (NaN
    where none) and of the whole projected silhouette (may extend beyond the image).
    """

    visible: np.ndarray  # int [R] visible pixels
    in_image: np.ndarray  # float64 [R] un-occluded silhouette area inside the image
    full: np.ndarray  # float64 [R] un-occluded silhouette area in total
    vis_box: np.ndarray  # float64 [R, 4]
    full_box: np.ndarray  # float64 [R, 4]

    def occlusion_truncation(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (occlusion, truncation) float64 [R] in [0, 1] (1 where undefined)."""
        visible = np.asarray(self.visible, dtype=np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            occ = np.clip(1.0 - visible / self.in_image, 0.0, 1.0)
            trunc = np.clip(1.0 - self.in_image / self.full, 0.0, 1.0)
        return np.nan_to_num(occ, nan=1.0), np.nan_to_num(trunc, nan=1.0)


@dataclass(frozen=True, eq=False)
class Detections:
    """One row per body: ``detected``, and where detected the estimated ground position ``xy``
    [R, 2], ``heading`` [R], ``score`` [R] and the estimated camera-frame ``depth`` [R]; plus the
    duplicates (``dup_row`` [K] the body they duplicate, ``dup_xy`` [K, 2], ``dup_heading``,
    ``dup_score``).  ``box`` [R, 4] is the detector's 2D box: the box of the visible pixels
    (a 2D head regresses the modal extent; the amodal completion only enters depth and
    bearing); a duplicate's box is the same (``dup_box``)."""

    detected: np.ndarray
    box: np.ndarray
    dup_box: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    score: np.ndarray
    depth: np.ndarray
    dup_row: np.ndarray
    dup_xy: np.ndarray
    dup_heading: np.ndarray
    dup_score: np.ndarray


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def detection_score(views: BodyViews, detectability: np.ndarray, z_frame: np.ndarray,
                    params: PerceptionParams) -> np.ndarray:
    """Return the confidence score float64 [R] in (0, 1) of each body (0 where no pixel).

    ``detectability`` and ``z_frame`` are standard normals [R] (the pair's and the image's).
    """
    occ, trunc = views.occlusion_truncation()
    h_vis = views.vis_box[:, 3] - views.vis_box[:, 1]
    r = params.score_pair_share
    noise = params.score_sigma * (math.sqrt(r) * np.asarray(detectability, np.float64)
                                  + math.sqrt(1.0 - r) * np.asarray(z_frame, np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        size = np.log(np.maximum(h_vis, 1e-6) / params.score_ref_px)
    logit = (params.score_bias + params.score_size * size - params.score_occlusion * occ
             - params.score_truncation * trunc + noise)
    score = 1.0 / (1.0 + np.exp(-logit))
    return np.where(np.asarray(views.visible) > 0, np.nan_to_num(score, nan=0.0), 0.0)


def estimate_depth(views: BodyViews, bias: np.ndarray, z_frame: np.ndarray,
                   params: PerceptionParams) -> np.ndarray:
    """Return the estimated camera-frame depth (m) float64 [R] of each body's centre from its
    apparent size (see the module docstring); ``bias`` and ``z_frame`` are standard normals."""
    h_vis = views.vis_box[:, 3] - views.vis_box[:, 1]
    h_full = views.full_box[:, 3] - views.full_box[:, 1]
    h = h_vis + params.amodal_completion * np.maximum(h_full - h_vis, 0.0)
    h = np.maximum(np.nan_to_num(h, nan=1.0), 1.0)
    size_depth = params.focal_px * params.prior_height / h + params.body_radius
    # pulled toward depth_center in log depth: a share of the relative distance
    pulled = size_depth * (params.depth_center / size_depth) ** params.depth_shrink
    sigma_frame = np.hypot(params.depth_jitter_rel, params.box_px_sigma / h)
    noise = params.depth_pair_sigma * np.asarray(bias, np.float64) + sigma_frame * z_frame
    return np.maximum(pulled * np.exp(noise), params.near_plane)


def estimate_bearing_u(views: BodyViews, z: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """Return the image column float64 [R] of each body's estimated centre: the visible box
    centre moved ``amodal_completion`` toward the whole silhouette's, plus pixel noise."""
    u_vis = 0.5 * (views.vis_box[:, 0] + views.vis_box[:, 2])
    u_full = 0.5 * (views.full_box[:, 0] + views.full_box[:, 2])
    u = u_vis + params.amodal_completion * (u_full - u_vis)
    return np.nan_to_num(u, nan=params.cx) + params.bearing_px_sigma * z


def detect(views: BodyViews, gt_heading: np.ndarray, cam_xy: np.ndarray, cam_yaw: np.ndarray,
           u: np.ndarray, bias: np.ndarray, detectability: np.ndarray,
           params: PerceptionParams) -> Detections:
    """Detect bodies (one row each) given their uniforms ``u`` [R, BODY_UNIFORMS].

    ``cam_xy`` [R, 2] and ``cam_yaw`` [R] are the pose of the body's camera, ``bias`` and
    ``detectability`` [R] the pair's standard normals (:func:`pair_normal` with salt 0 and
    :data:`DETECT_SALT`).  See :class:`Detections` for what is returned.
    """
    u = np.asarray(u, dtype=np.float64).reshape(-1, BODY_UNIFORMS)
    z = ndtri(np.clip(u[:, :4], 1e-12, 1.0 - 1e-12))
    score = detection_score(views, detectability, z[:, 0], params)
    detected = ((score >= params.score_threshold)
                & (np.asarray(views.visible) >= params.min_pixels))
    depth = estimate_depth(views, bias, z[:, 1], params)
    u_c = estimate_bearing_u(views, z[:, 2], params)
    lateral = depth * (u_c - params.cx) / params.focal_px
    xy = to_world(np.stack([depth, lateral], axis=1), cam_xy, cam_yaw)
    heading = gt_heading + params.heading_sigma * z[:, 3]
    heading = heading + np.where(u[:, 4] < params.heading_flip_prob, math.pi, 0.0)
    heading = np.mod(heading + math.pi, 2.0 * math.pi) - math.pi
    occ, _ = views.occlusion_truncation()
    dup_score = score * params.duplicate_score_factor
    dup = (detected & (u[:, 5] < params.duplicate_rate * occ)
           & (dup_score >= params.score_threshold))
    rows = np.nonzero(dup)[0]
    d_depth = depth[rows] * (1.0 + params.duplicate_depth_rel * (2.0 * u[rows, 6] - 1.0))
    # the duplicate box sits on the visible part only (no amodal completion)
    u_vis = 0.5 * (views.vis_box[rows, 0] + views.vis_box[rows, 2])
    d_xy = to_world(np.stack([d_depth, d_depth * (u_vis - params.cx) / params.focal_px], 1),
                    cam_xy[rows], cam_yaw[rows])
    vb = views.vis_box
    return Detections(detected, vb, vb[rows].reshape(-1, 4), xy, heading, score, depth, rows,
                      d_xy.reshape(-1, 2), heading[rows], dup_score[rows])


def false_positives(u_pair: np.ndarray, cam_xy: np.ndarray, cam_yaw: np.ndarray,
                    params: PerceptionParams) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                       np.ndarray]:
    """Clutter false positives of images given their uniforms ``u_pair`` [Q, PAIR_UNIFORMS].

    Returns ``(image index [F], xy [F, 2], heading [F], score [F])``, ordered by image then
    slot.
    """
    u_pair = np.asarray(u_pair, dtype=np.float64).reshape(-1, PAIR_UNIFORMS)
    q = len(u_pair)
    if params.false_positive_rate <= 0 or q == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    count = np.minimum(poisson.ppf(u_pair[:, 0], params.false_positive_rate), FP_SLOTS)
    count = count.astype(np.int64)
    slots = u_pair[:, 1:].reshape(q, FP_SLOTS, _FP_UNIFORMS)
    img, slot = np.nonzero(np.arange(FP_SLOTS)[None, :] < count[:, None])
    s = slots[img, slot]
    depth = 1.0 + s[:, 0] * (params.false_positive_max_depth - 1.0)
    tan_half = math.tan(params.hfov / 2.0)
    lateral = depth * tan_half * (2.0 * s[:, 1] - 1.0)
    xy = to_world(np.stack([depth, lateral], axis=1), cam_xy[img], cam_yaw[img])
    heading = (2.0 * s[:, 2] - 1.0) * math.pi
    lo = params.score_threshold
    score = lo + s[:, 3] * (params.false_positive_max_score - lo)
    return img.astype(np.int64), xy.reshape(-1, 2), heading, score
