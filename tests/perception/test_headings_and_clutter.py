"""What the detector reports beyond positions and scores: the headings of true detections
(front/back flips) and where clutter false positives fall in the view."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from t2fpv_bench.perception import PerceptionParams, perceive_images, scene_headings
from t2fpv_bench.perception.camera import to_camera
from t2fpv_bench.perception.detector import (
    BODY_UNIFORMS,
    FP_SLOTS,
    PAIR_UNIFORMS,
    BodyViews,
    detect,
    false_positives,
)
from t2fpv_bench.perception.render import render_view
from t2fpv_bench.raw import RawTrajectories

P = PerceptionParams()


def _views(n: int) -> BodyViews:
    """``n`` copies of one clear body 8 m straight ahead."""
    r = render_view(np.zeros(2), 0.0, np.array([[8.0, 0.0]]), P)
    return BodyViews(*(np.repeat(a, n, axis=0)
                       for a in (r.visible, r.in_image, r.full, r.vis_box, r.extent)))


def test_a_body_is_flipped_exactly_when_its_flip_uniform_is_below_the_probability() -> None:
    # heading noise uniform 0.5 (no noise); flip uniforms below, at and above 0.05
    flip_u = np.array([0.01, 0.049, 0.05, 0.5, 0.99])
    u = np.full((len(flip_u), BODY_UNIFORMS), 0.5)
    u[:, 4] = flip_u
    zeros = np.zeros(len(flip_u))
    gt = np.full(len(flip_u), 0.3)
    det = detect(_views(len(flip_u)), gt, np.zeros((len(flip_u), 2)), zeros, u, zeros, zeros, P)
    assert det.detected.all()
    np.testing.assert_allclose(det.heading, [0.3 - math.pi, 0.3 - math.pi, 0.3, 0.3, 0.3])


def test_about_one_detected_heading_in_twenty_is_reversed() -> None:
    # 400 images of one pedestrian walking along +x, seen from behind by a standing ego
    n = 400
    xy = np.zeros((n, 2, 2))
    xy[:, 0, 0] = np.arange(n) * 1e-6  # the ego, standing
    xy[:, 1] = np.stack([8.0 + 0.2 * np.arange(n), np.zeros(n)], 1)
    traj = RawTrajectories("f.txt", "ab" * 32, np.arange(n) * 10, np.array([1, 2]), xy)
    quiet = dataclasses.replace(P, false_positive_rate=0.0, duplicate_rate=0.0)
    img = perceive_images(traj, np.zeros(n, int), np.arange(n), quiet, seed=0)
    gt = scene_headings(traj, quiet)[img.pair_row[img.det_pair], img.det_ped]
    assert len(gt) > 0.9 * n
    diff = np.abs(np.angle(np.exp(1j * (img.det_heading - gt))))
    reversed_share = (diff > math.pi / 2).mean()
    assert 0.02 < reversed_share < 0.10  # heading_flip_prob 0.05 (inverted: 0.95)
    assert np.median(diff[diff < math.pi / 2]) < 2 * P.heading_sigma


def test_clutter_lies_where_its_uniforms_put_it_across_the_whole_field_of_view() -> None:
    params = dataclasses.replace(P, false_positive_rate=0.5)
    u = np.zeros((1, PAIR_UNIFORMS))
    u[0, 0] = 1.0  # the count uniform at 1: every slot used
    # per slot: depth, bearing, heading, score uniforms
    u[0, 1:] = np.array([[0.0, 0.0, 0.5, 0.0],     # 1 m, the left edge of the view
                         [1.0, 1.0, 0.75, 1.0],    # the farthest depth, the right edge
                         [0.5, 0.5, 0.0, 0.5],     # half-way, straight ahead
                         [0.25, 0.25, 1.0, 0.25]]).ravel()  # a quarter left of the centre
    assert FP_SLOTS == 4
    cam_xy, yaw = np.array([[2.0, 3.0]]), np.array([math.pi / 2])  # looking along +y
    img, xy, heading, score = false_positives(u, cam_xy, yaw, params)
    np.testing.assert_array_equal(img, [0, 0, 0, 0])
    far = params.false_positive_max_depth
    depth = np.array([1.0, far, 1.0 + 0.5 * (far - 1.0), 1.0 + 0.25 * (far - 1.0)])
    tan_half = math.tan(params.hfov / 2)
    lateral = depth * tan_half * np.array([-1.0, 1.0, 0.0, -0.5])
    np.testing.assert_allclose(to_camera(xy, cam_xy, yaw), np.stack([depth, lateral], 1),
                               atol=1e-9)
    # looking along +y, the camera's right is +x
    assert xy[0, 0] < 2.0 < xy[1, 0]
    np.testing.assert_allclose(heading, [0.0, 0.5 * math.pi, -math.pi, math.pi])
    lo, hi = params.score_threshold, params.false_positive_max_score
    np.testing.assert_allclose(score, [lo, hi, 0.5 * (lo + hi), lo + 0.25 * (hi - lo)])


def test_clutter_of_many_images_spreads_over_both_sides_of_the_view() -> None:
    rng = np.random.default_rng(0)
    n = 2000
    params = dataclasses.replace(P, false_positive_rate=1.0)
    cam_xy, yaw = rng.uniform(-5, 5, (n, 2)), rng.uniform(-math.pi, math.pi, n)
    img, xy, _, _ = false_positives(rng.random((n, PAIR_UNIFORMS)), cam_xy, yaw, params)
    cam = to_camera(xy, cam_xy[img], yaw[img])
    bearing = cam[:, 1] / cam[:, 0]  # tan of the angle off the axis, right positive
    tan_half = math.tan(params.hfov / 2)
    assert len(bearing) > 1000
    assert (np.abs(bearing) <= tan_half + 1e-9).all() and (cam[:, 0] >= 1.0 - 1e-9).all()
    assert (bearing > 0).mean() == pytest.approx(0.5, abs=0.05)
    assert (bearing > tan_half / 2).mean() == pytest.approx(0.25, abs=0.04)
    assert (bearing < -tan_half / 2).mean() == pytest.approx(0.25, abs=0.04)
