"""Simulated monocular 3D pedestrian detector on the rendered visibility.

For every body drawn in an ego image the detector fires with probability
``p = p_detect_max * (1 - occlusion) ** occlusion_power * (1 - truncation) ** truncation_power *
(1 - exp(-visible / pixel_scale))`` (zero below ``min_pixels`` visible pixels), where
``occlusion = 1 - visible / in_image`` and ``truncation = 1 - in_image / full`` (the part of the
silhouette cut off by the image border).  Misses are correlated over time: the detector fires
where ``sqrt(r) * d + sqrt(1 - r) * z < Phi^-1(p)`` (``r = detect_pair_share``), with ``d`` a
standard normal "detectability" an ego keeps for one pedestrian (contrast, clothing, pose: a
detector misses a given person consistently) and ``z`` drawn anew per image, so every image
keeps the probability ``p`` while a pair is detected mostly in all or in few frames.

A detection is the body's ground position, perturbed in the camera frame: Gaussian depth
error with standard deviation ``depth_sigma0 + depth_sigma_rel * depth`` (monocular depth is
weak) and lateral error ``lateral_sigma0 + lateral_sigma_rel * depth``, then mapped back to the
world.  A share ``depth_bias_share`` of the
depth error variance is a bias that an ego keeps for one pedestrian (a monocular detector
misjudges a given person's size consistently), the rest is drawn anew every frame.  Its
heading is the body's GT heading plus Gaussian noise, reversed with probability
``heading_flip_prob``.  Each image adds a Poisson number (mean ``false_positive_rate``, at most
``FP_SLOTS``) of false positives, uniform in the horizontal FOV at depths 1 m ..
``false_positive_max_depth``, with a uniform heading.

Randomness: every (ego, frame) image has its own generator, seeded from
``SeedSequence([seed, values sha256 of the raw file, ego id, frame id])`` (the canonical hash of
its parsed values, :func:`~t2fpv_bench.perception.identity.values_sha256`, so the file's
formatting does not matter).  One call draws
the image's uniforms in a fixed layout (``PAIR_UNIFORMS`` for the false positives, then
``BODY_UNIFORMS`` per other pedestrian present in the frame, in column order), so the result of
an image depends only on that key and the scene, never on which windows, workers or order
asked for it.  The per-(ego, pedestrian) depth bias and detectability are standard normals
computed by a counter-based hash (splitmix64) of ``(seed, sha256, ego id, pedestrian id)`` (with
a different salt each), equally independent of order.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtri
from scipy.stats import poisson

from t2fpv_bench.perception.camera import to_world
from t2fpv_bench.perception.params import PerceptionParams

#: Most false positives one image can hold.
FP_SLOTS = 4
#: Uniforms per false-positive slot: depth, bearing, heading.
_FP_UNIFORMS = 3
#: Uniforms drawn per image before the per-body block: FP count, then FP slots.
PAIR_UNIFORMS = 1 + FP_SLOTS * _FP_UNIFORMS
#: Uniforms per other pedestrian: detect, depth noise, lateral noise, heading noise, flip.
BODY_UNIFORMS = 5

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


def detection_probability(visible: np.ndarray, in_image: np.ndarray, full: np.ndarray,
                          params: PerceptionParams) -> np.ndarray:
    """Return the probability that each body is detected (see the module docstring)."""
    visible = np.asarray(visible, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        occ = np.clip(1.0 - visible / in_image, 0.0, 1.0)
        trunc = np.clip(1.0 - in_image / full, 0.0, 1.0)
    occ = np.nan_to_num(occ, nan=1.0)
    trunc = np.nan_to_num(trunc, nan=1.0)
    p = (params.p_detect_max * (1.0 - occ) ** params.occlusion_power
         * (1.0 - trunc) ** params.truncation_power
         * (1.0 - np.exp(-visible / params.pixel_scale)))
    return np.where(visible >= params.min_pixels, p, 0.0)


def detect(visible: np.ndarray, in_image: np.ndarray, full: np.ndarray, axis_cam: np.ndarray,
           gt_heading: np.ndarray, cam_xy: np.ndarray, cam_yaw: np.ndarray, u: np.ndarray,
           bias: np.ndarray, params: PerceptionParams,
           detectability: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray,
                                                             np.ndarray]:
    """Detect bodies (one row each) given their uniforms ``u`` [R, BODY_UNIFORMS].

    ``axis_cam`` [R, 2] is the body's (depth, lateral) in its camera, ``cam_xy`` [R, 2] and
    ``cam_yaw`` [R] that camera's pose, ``bias`` [R] the standard normal depth bias of the
    (ego, pedestrian) pair (:func:`pair_normal`), ``detectability`` [R] the pair's standard
    normal detectability (:func:`pair_normal` with :data:`DETECT_SALT`; without it every
    image's detection is independent).  Returns ``(detected bool [R], xy [R, 2],
    heading [R])`` (xy and heading are meaningful where detected).
    """
    u = np.asarray(u, dtype=np.float64).reshape(-1, BODY_UNIFORMS)
    p = detection_probability(visible, in_image, full, params)
    r = params.detect_pair_share
    if detectability is not None and r > 0:
        z_det = (math.sqrt(r) * np.asarray(detectability, dtype=np.float64)
                 + math.sqrt(1.0 - r) * ndtri(np.clip(u[:, 0], 1e-12, 1.0 - 1e-12)))
        detected = (z_det < ndtri(np.clip(p, 1e-300, 1.0))) & (p > 0)
    else:
        detected = u[:, 0] < p
    depth = axis_cam[:, 0]
    eps = np.clip(u[:, 1:4], 1e-12, 1.0 - 1e-12)
    z = ndtri(eps)
    sd_depth = params.depth_sigma0 + params.depth_sigma_rel * np.abs(depth)
    sd_lat = params.lateral_sigma0 + params.lateral_sigma_rel * np.abs(depth)
    w = params.depth_bias_share
    depth_z = math.sqrt(w) * np.asarray(bias, dtype=np.float64) + math.sqrt(1.0 - w) * z[:, 0]
    noisy = np.stack([depth + sd_depth * depth_z, axis_cam[:, 1] + sd_lat * z[:, 1]], axis=1)
    noisy[:, 0] = np.maximum(noisy[:, 0], params.near_plane)
    xy = to_world(noisy, cam_xy, cam_yaw)
    heading = gt_heading + params.heading_sigma * z[:, 2]
    heading = heading + np.where(u[:, 4] < params.heading_flip_prob, math.pi, 0.0)
    heading = np.mod(heading + math.pi, 2.0 * math.pi) - math.pi
    return detected, xy, heading


def false_positives(u_pair: np.ndarray, cam_xy: np.ndarray, cam_yaw: np.ndarray,
                    params: PerceptionParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """False positives of images given their uniforms ``u_pair`` [Q, PAIR_UNIFORMS].

    Returns ``(image index [F], xy [F, 2], heading [F])``, ordered by image then slot.
    """
    u_pair = np.asarray(u_pair, dtype=np.float64).reshape(-1, PAIR_UNIFORMS)
    q = len(u_pair)
    if params.false_positive_rate <= 0 or q == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros(0)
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
    return img.astype(np.int64), xy, heading
