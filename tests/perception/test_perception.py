"""Simulated FPV perception on hand-made scenes with known answers."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from t2fpv_bench.perception import PerceptionParams, perceive_images, perceive_windows
from t2fpv_bench.perception.camera import headings, project, to_camera, to_world
from t2fpv_bench.perception.detector import (
    BODY_UNIFORMS,
    BodyViews,
    body_heights,
    detect,
    detection_score,
    estimate_bearing_u,
    estimate_depth,
    image_uniforms,
    pair_normal,
)
from t2fpv_bench.perception.identity import values_sha256
from t2fpv_bench.perception.params import step_seconds
from t2fpv_bench.perception.render import render_view
from t2fpv_bench.perception.tracker import kalman_model, kf_predict, kf_update, track_windows
from t2fpv_bench.raw import RawTrajectories

P = PerceptionParams()


def view(*others: tuple[float, float], params: PerceptionParams = P):
    """Render bodies at camera-frame (depth, lateral) points from a camera at the origin
    looking along +x (lateral right = -y)."""
    xy = np.array([[d, -lat] for d, lat in others], dtype=np.float64)
    return render_view(np.zeros(2), 0.0, xy, params)


def make_traj(xy: np.ndarray, name: str = "scene.txt") -> RawTrajectories:
    xy = np.asarray(xy, dtype=np.float64)
    t, p = xy.shape[:2]
    return RawTrajectories(name, "ab" * 32, np.arange(t) * 10, np.arange(1, p + 1), xy)


# --- camera -----------------------------------------------------------------------------


def test_camera_intrinsics_match_the_paper() -> None:
    assert P.focal_px == 360.0
    assert math.degrees(P.vfov) == pytest.approx(67.38, abs=0.01)
    assert math.degrees(P.hfov) == pytest.approx(83.27, abs=0.01)
    uv = project(np.array([5.0, 5.0]), np.array([0.0, 5.0 * math.tan(P.hfov / 2)]),
                 np.array([P.camera_height, P.camera_height]), P)
    np.testing.assert_allclose(uv, [[320.0, 240.0], [640.0, 240.0]])


def test_camera_frame_round_trip_and_orientation() -> None:
    cam = np.array([1.0, 2.0])
    yaw = math.pi / 2  # looking along +y: +x is to the right
    dl = to_camera(np.array([[1.0, 5.0], [3.0, 2.0]]), cam, yaw)
    np.testing.assert_allclose(dl, [[3.0, 0.0], [0.0, 2.0]], atol=1e-12)
    np.testing.assert_allclose(to_world(dl, cam, yaw), [[1.0, 5.0], [3.0, 2.0]], atol=1e-12)


def test_heading_follows_travel_with_slerp_corner_and_standing_hold() -> None:
    # east 3 steps, then north 2 steps, then stand 2 steps
    pts = [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (3, 2), (3, 2)]
    xy = np.array(pts, dtype=np.float64)[:, None, :]
    yaw = headings(xy, np.ones((len(pts), 1), bool), 0.4, P)[:, 0]
    np.testing.assert_allclose(yaw[:3], 0.0, atol=1e-12)
    assert yaw[3] == pytest.approx(math.pi / 4)  # midpoint of east and north
    np.testing.assert_allclose(yaw[4:], math.pi / 2, atol=1e-12)  # standing keeps heading


def test_heading_slerp_takes_the_shortest_arc() -> None:
    a, b = math.radians(170), math.radians(-170)
    p1 = np.array([math.cos(a), math.sin(a)])
    xy = np.array([[0.0, 0.0], p1, p1 + [math.cos(b), math.sin(b)]])[:, None, :]
    yaw = headings(xy, np.ones((3, 1), bool), 0.4, P)[:, 0]
    assert abs(abs(yaw[1]) - math.pi) < 1e-9  # 180 deg, not 0 deg


def test_eth_content_has_longer_steps() -> None:
    assert step_seconds("eth/test/biwi_eth.txt") == pytest.approx(0.6667, abs=1e-3)
    assert step_seconds("hotel/train/biwi_eth_train.txt") == pytest.approx(0.6667, abs=1e-3)
    assert step_seconds("hotel/test/biwi_hotel.txt") == 0.4


# --- render -----------------------------------------------------------------------------


def test_body_straight_ahead_has_the_projected_size() -> None:
    r = view((10.0, 0.0))
    ys, xs = np.nonzero(r.ids == 0)
    assert xs.max() - xs.min() + 1 == pytest.approx(0.5 * 360 / 10, abs=2)
    assert ys.max() - ys.min() + 1 == pytest.approx(1.75 * 360 / 10, abs=3)
    assert r.visible[0] == np.count_nonzero(r.ids == 0)
    assert r.in_image[0] == pytest.approx(r.full[0])
    assert r.visible[0] == pytest.approx(r.full[0], rel=0.1)


def test_body_directly_behind_another_is_hidden_and_partly_behind_is_partly_hidden() -> None:
    alone = view((10.0, 0.0)).visible[0]
    hidden = view((5.0, 0.0), (10.0, 0.0))
    assert hidden.visible[1] == 0
    assert hidden.visible[0] > 0
    partly = view((5.0, 0.0), (10.0, 0.4))
    assert 0 < partly.visible[1] < alone
    assert partly.in_image[1] == pytest.approx(view((10.0, 0.4)).in_image[0])


def test_nearest_body_wins_regardless_of_input_order() -> None:
    a = view((10.0, 0.0), (5.0, 0.0))
    assert a.visible[0] == 0 and a.visible[1] > 0


def test_bodies_outside_the_view_get_no_pixels() -> None:
    r = view((5.0, 20.0), (5.0, -20.0), (-5.0, 0.0), (-0.5, 0.1), (np.nan, np.nan))
    np.testing.assert_array_equal(r.visible, 0)
    assert (r.ids == -1).all()


def test_pixel_counts_shrink_with_distance() -> None:
    counts = [view((d, 0.0)).visible[0] for d in (2.0, 4.0, 8.0, 16.0, 32.0)]
    assert all(a > b for a, b in zip(counts[:-1], counts[1:], strict=True))
    # far away the body is a 0.5 x 1.75 m rectangle: area = f^2 * 0.875 / d^2
    assert counts[3] == pytest.approx(360**2 * 0.875 / 16**2, rel=0.15)


def test_body_crossing_the_near_plane_is_clipped_not_dropped() -> None:
    # right beside the camera, most of it behind the near plane
    r = view((0.05, 0.3))
    assert r.visible[0] > 1000
    ys, xs = np.nonzero(r.ids == 0)
    assert xs.min() > 320  # it is to the right
    assert xs.max() == 639  # and runs off the image edge
    assert r.in_image[0] < r.full[0]


def test_camera_inside_a_body_does_not_draw_it() -> None:
    r = view((0.1, 0.05), (5.0, 0.0))
    assert r.visible[0] == 0
    assert r.visible[1] > 0


def test_truncation_at_the_image_border() -> None:
    edge = 5.0 * math.tan(P.hfov / 2)
    r = view((5.0, edge))  # the body's axis on the right image border: about half cut off
    assert r.in_image[0] / r.full[0] == pytest.approx(0.5, abs=0.1)
    assert r.visible[0] == pytest.approx(r.in_image[0], rel=0.1)


# --- detector ---------------------------------------------------------------------------


#: No noise, no pull toward the training depth: the pure geometry of the size cue.
EXACT = dataclasses.replace(P, depth_pair_sigma=0.0, depth_jitter_rel=0.0, box_px_sigma=0.0,
                            bearing_px_sigma=0.0, depth_shrink=0.0)


def views_of(*bodies: tuple[float, float], heights=None, params: PerceptionParams = P):
    """BodyViews of bodies at camera-frame (depth, lateral) points, as the detector sees them."""
    xy = np.array([[d, -lat] for d, lat in bodies], dtype=np.float64)
    r = render_view(np.zeros(2), 0.0, xy, params, heights)
    return BodyViews(r.visible, r.in_image, r.full, r.vis_box, r.extent)


def exact_depth(*bodies, heights=None, params: PerceptionParams = EXACT) -> np.ndarray:
    zero = np.zeros(len(bodies))
    return estimate_depth(views_of(*bodies, heights=heights, params=params), zero, zero, params)


def test_a_taller_person_looks_closer_and_a_shorter_one_farther() -> None:
    d = exact_depth((8.0, 0.0), (8.0, 3.0), (8.0, -3.0), heights=np.array([1.70, 1.90, 1.50]))
    assert d[0] == pytest.approx(8.0, rel=0.03)  # the prior height: about right
    assert d[1] < 8.0 * 0.92  # 1.90 m tall: depth underestimated by about 1.7 / 1.9
    assert d[2] > 8.0 * 1.08  # 1.50 m: overestimated
    # the same for every ego: one height per pedestrian, shared by all egos and frames
    h = body_heights(0, "ab" * 32, np.arange(4000), P)
    assert h.mean() == pytest.approx(P.body_height, abs=0.01)
    assert h.std() == pytest.approx(P.body_height_sd, abs=0.01)
    assert h.min() >= P.body_height_range[0] and h.max() <= P.body_height_range[1]
    traj = crowd()
    img = perceive_images(traj, np.arange(12), np.full(12, 5), P, seed=0)
    hts = body_heights(0, values_sha256(traj), traj.ped_ids, P)
    np.testing.assert_array_equal(img.body_height, hts[img.body_ped])


def test_a_truncated_body_looks_farther_the_close_range_bias() -> None:
    # feet leave the image below about 1.6 * 360 / 240 = 2.4 m
    near, mid = views_of((1.8, 0.0)), views_of((5.0, 0.0))
    assert near.occlusion_truncation()[1][0] > 0.1 and mid.occlusion_truncation()[1][0] < 0.01
    d_near, d_mid = exact_depth((1.8, 0.0)), exact_depth((5.0, 0.0))
    assert d_near[0] > 1.8 * 1.03  # box shrunk by the image border: too far
    assert d_mid[0] == pytest.approx(5.0, rel=0.03)
    # without amodal completion the bias is larger
    raw = exact_depth((1.8, 0.0), params=dataclasses.replace(EXACT, amodal_completion=0.0))
    assert raw[0] > d_near[0]


def test_an_occluded_body_gets_a_box_centre_shifted_to_its_visible_part() -> None:
    # the right half of the far body is hidden behind a near one
    partial = dataclasses.replace(EXACT, amodal_completion=0.5)
    v = views_of((4.0, 0.25), (10.0, 0.0), params=partial)
    alone = views_of((10.0, 0.0), params=partial)
    assert v.occlusion_truncation()[0][1] > 0.2
    zero = np.zeros(2)
    u = estimate_bearing_u(v, zero, partial)[1]
    u_alone = estimate_bearing_u(alone, np.zeros(1), partial)[0]
    assert u < u_alone - 1.0  # toward the visible (left) part
    assert u > v.vis_box[1, 0]  # but still on the body


def test_depth_is_pulled_toward_the_training_depth() -> None:
    params = dataclasses.replace(EXACT, depth_shrink=0.05, depth_center=7.0)
    d = exact_depth((3.0, 0.0), (15.0, 3.0), params=params)
    assert d[0] > 3.0 + 0.1 and d[1] < 15.0 - 0.2  # near too far, far too near
    plain = exact_depth((3.0, 0.0), (15.0, 3.0))
    np.testing.assert_allclose(d, plain * (7.0 / plain) ** 0.05)


def test_bearing_error_stays_small_off_axis_depth_error_lies_along_the_ray() -> None:
    params = dataclasses.replace(P, false_positive_rate=0.0, duplicate_rate=0.0)
    n = 400
    truth = np.array([8.0, 5.0])  # about 32 degrees off-axis (camera looks along +x)
    xy = np.zeros((n, 2, 2))
    xy[:, 1] = truth
    xy[:, 0, 0] = np.arange(n) * 1e-6  # standing still (distinct frames only)
    img = perceive_images(make_traj(xy), np.zeros(n, int), np.arange(n), params, seed=1)
    assert (img.det_ped == 1).sum() > 0.9 * n
    err = img.det_xy[img.det_ped == 1] - truth
    ray = truth / np.linalg.norm(truth)
    along = err @ ray
    across = err @ np.array([-ray[1], ray[0]])
    assert np.abs(across).std() < 0.08  # a few pixels of bearing noise at 9.4 m
    assert along.std() > 3.0 * across.std()


def test_depth_error_has_a_pair_share_and_a_per_frame_jitter_share() -> None:
    n = 60
    xy = np.zeros((n, 2, 2))
    xy[:, 1] = [8.0, 0.0]
    xy[:, 0, 0] = np.arange(n) * 1e-6
    traj = make_traj(xy)
    quiet = dataclasses.replace(P, false_positive_rate=0.0, duplicate_rate=0.0,
                                depth_jitter_rel=0.0, box_px_sigma=0.0, bearing_px_sigma=0.0)
    img = perceive_images(traj, np.zeros(n, int), np.arange(n), quiet, seed=1)
    np.testing.assert_allclose(img.det_xy, np.broadcast_to(img.det_xy[0], img.det_xy.shape),
                               atol=1e-4)  # only the pair's offset: the same every frame
    noisy = perceive_images(traj, np.zeros(n, int), np.arange(n),
                            dataclasses.replace(quiet, depth_jitter_rel=0.04), seed=1)
    assert noisy.det_xy[:, 0].std() > 0.15  # 4 % of 8 m per frame
    z = pair_normal(0, "ab" * 32, np.repeat(np.arange(200), 200), np.tile(np.arange(200), 200))
    assert abs(z.mean()) < 0.02 and abs(z.std() - 1.0) < 0.02
    np.testing.assert_array_equal(
        pair_normal(0, "ab" * 32, np.array([3, 9]), np.array([4, 1])),
        pair_normal(0, "ab" * 32, np.array([9, 3]), np.array([1, 4]))[::-1],
    )


def test_score_falls_with_occlusion_truncation_and_size() -> None:
    v = views_of((5.0, 0.0), (20.0, 0.0), (5.0, 5.0 * math.tan(P.hfov / 2)))
    hidden = views_of((4.0, 0.3), (8.0, 0.0))
    zero = np.zeros(3)
    s = detection_score(v, zero, zero, P)
    assert s[0] > s[1] and s[0] > s[2]  # small and truncated bodies score lower
    s_occ = detection_score(hidden, zero[:2], zero[:2], P)
    assert s_occ[1] < detection_score(views_of((8.0, 0.0)), zero[:1], zero[:1], P)[0]
    assert s[0] > 0.9  # a clear 5 m body: a confident detection


def test_detectability_correlates_misses_of_a_pair() -> None:
    pairs, frames = 300, 8
    rows = pairs * frames
    v = views_of((16.0, 0.0))
    rep = BodyViews(*(np.repeat(a, rows, axis=0) for a in
                      (v.visible, v.in_image, v.full, v.vis_box, v.full_box)))
    u = np.random.default_rng(0).random((rows, BODY_UNIFORMS))
    d = np.repeat(np.random.default_rng(1).standard_normal(pairs), frames)
    zeros = np.zeros(rows)
    hits = {}
    for share in (0.0, 1.0):
        params = dataclasses.replace(P, score_pair_share=share, score_bias=-1.0)
        det = detect(rep, zeros, np.zeros((rows, 2)), zeros, u, zeros, d, params)
        hits[share] = det.detected.reshape(pairs, frames).sum(axis=1)
        assert 0.2 < det.detected.mean() < 0.8
    assert set(np.unique(hits[1.0])) <= {0, frames}  # all or nothing per pair
    assert 0 < hits[0.0].var() < 0.5 * hits[1.0].var()


def test_false_positives_are_low_score_and_duplicates_come_from_occlusion() -> None:
    params = dataclasses.replace(P, false_positive_rate=2.0, duplicate_rate=1.0)
    traj = crowd()
    ego, row = np.meshgrid(np.arange(12), np.arange(14))
    img = perceive_images(traj, ego.ravel(), row.ravel(), params, seed=0)
    fp = img.det_ped < 0
    assert fp.sum() > 100
    assert img.det_score[fp].mean() < img.det_score[~fp].mean() - 0.3
    assert (img.det_score >= params.score_threshold).all()


def test_image_randomness_depends_only_on_its_key() -> None:
    a = image_uniforms(0, "ab" * 32, 5, 120, 3)
    np.testing.assert_array_equal(a, image_uniforms(0, "ab" * 32, 5, 120, 3))
    for other in (image_uniforms(1, "ab" * 32, 5, 120, 3),
                  image_uniforms(0, "cd" * 32, 5, 120, 3),
                  image_uniforms(0, "ab" * 32, 6, 120, 3),
                  image_uniforms(0, "ab" * 32, 5, 130, 3)):
        assert not np.array_equal(a, other)


def crowd(n_peds: int = 12, n_frames: int = 14, seed: int = 3) -> RawTrajectories:
    rng = np.random.default_rng(seed)
    start = rng.uniform(0, 12, (n_peds, 2))
    ang = rng.uniform(-np.pi, np.pi, n_peds)
    vel = 0.5 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    xy = start[None] + np.arange(n_frames)[:, None, None] * vel[None]
    xy[:3, 0] = np.nan  # someone arrives late
    return make_traj(xy)


def test_detections_do_not_depend_on_which_images_are_asked_or_their_order() -> None:
    traj = crowd()
    ego, row = np.meshgrid(np.arange(12), np.arange(14))
    ego, row = ego.ravel(), row.ravel()
    full = perceive_images(traj, ego, row, P, seed=7)
    pick = np.array([40, 3, 100, 77, 5])
    part = perceive_images(traj, ego[pick], row[pick], P, seed=7)
    for j, q in enumerate(pick):
        a = full.det_pair == q
        b = part.det_pair == j
        np.testing.assert_array_equal(full.det_ped[a], part.det_ped[b])
        np.testing.assert_array_equal(full.det_xy[a], part.det_xy[b])
    other_seed = perceive_images(traj, ego, row, P, seed=8)
    assert not np.array_equal(full.det_xy, other_seed.det_xy)


# --- tracker ----------------------------------------------------------------------------


def test_batched_kalman_equals_filterpy_step_by_step() -> None:
    dt = 0.4
    model = kalman_model(dt, P)
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.H, kf.Q, kf.R = model.F, model.H, model.Q, model.R
    kf.x = np.array([1.0, 0.0, 2.0, 0.0])
    kf.P = model.P0.copy()
    x = kf.x[None].copy()
    cov = model.P0[None].copy()
    zs = [[1.5, 2.2], None, [2.6, 2.9], [3.1, 3.0], None, [4.4, 3.9]]
    for z in zs:
        kf.predict()
        x, cov = kf_predict(x, cov, model)
        if z is not None:
            kf.update(np.array(z))
            x, cov = kf_update(x, cov, np.array([z], dtype=np.float64), model)
        np.testing.assert_allclose(x[0], kf.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(cov[0], kf.P, rtol=1e-10, atol=1e-12)


def walkers_detections(steps: int = 8, windows: int = 1):
    """Two walkers 4 m apart, walking along +x at 1.25 m/s, detected every step (window 0)."""
    rows = []
    for w in range(windows):
        for k in range(steps):
            for j, y in enumerate((0.0, 4.0)):
                rows.append((w, k, 0.5 * k, y + 0.05 * (-1) ** k, j))
    a = np.array(rows)
    return a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2:4], a[:, 4].astype(int)


def test_two_separated_walkers_give_two_tracks_without_id_switch() -> None:
    win, step, xy, who = walkers_detections(windows=3)
    trk = track_windows(win, step, xy, np.zeros(len(win)), 3, 0.4, P)
    assert len(trk.window) == 6
    np.testing.assert_array_equal(np.bincount(trk.window), [2, 2, 2])
    for m in range(len(trk.window)):
        assert not np.isnan(trk.xy[m]).any()  # matched every step
        ys = trk.xy[m, :, 1]
        assert (np.abs(ys - ys[0]) < 1.0).all()  # stays on one walker
        np.testing.assert_allclose(trk.xy[m, :, 0], 0.5 * np.arange(8), atol=0.2)
    assert set(trk.track_id[trk.window == 1]) == {0, 1}


def test_single_detection_is_not_a_confirmed_track() -> None:
    xy = np.array([[1.0, 1.0]])
    strict = track_windows(np.array([0]), np.array([3]), xy, np.zeros(1), 1, 0.4,
                           dataclasses.replace(P, min_hits=2))
    assert len(strict.window) == 0
    loose = track_windows(np.array([0]), np.array([3]), xy, np.zeros(1), 1, 0.4,
                          dataclasses.replace(P, min_hits=1))
    assert len(loose.window) == 1
    assert np.isnan(loose.xy[0, [0, 1, 2, 4, 5, 6, 7]]).all()
    np.testing.assert_allclose(loose.xy[0, 3], [1.0, 1.0])


def test_track_points_only_where_matched_and_death_after_max_age() -> None:
    params = dataclasses.replace(P, max_age=1, min_hits=2)
    # one walker detected at steps 0,1,2 then missing 3,4 (> max_age) then 5,6,7
    steps = np.array([0, 1, 2, 5, 6, 7])
    xy = np.stack([0.4 * steps, np.zeros(6)], axis=1)
    trk = track_windows(np.zeros(6, int), steps, xy, np.zeros(6), 1, 0.4, params)
    assert len(trk.window) == 2  # the gap kills the first track; a new one is born
    valid = ~np.isnan(trk.xy[..., 0])
    np.testing.assert_array_equal(valid[0], [1, 1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(valid[1], [0, 0, 0, 0, 0, 1, 1, 1])
    # with a gap of one step (<= max_age) the track survives
    steps = np.array([0, 1, 2, 4, 5])
    xy = np.stack([0.4 * steps, np.zeros(5)], axis=1)
    trk = track_windows(np.zeros(5, int), steps, xy, np.zeros(5), 1, 0.4, params)
    assert len(trk.window) == 1
    np.testing.assert_array_equal(~np.isnan(trk.xy[0, :, 0]), [1, 1, 1, 0, 1, 1, 0, 0])


def test_low_score_detections_extend_tracks_but_start_none() -> None:
    steps = np.arange(8)
    xy = np.stack([0.4 * steps, np.zeros(8)], axis=1)
    low = np.full(8, 0.2)
    trk = track_windows(np.zeros(8, int), steps, xy, np.zeros(8), 1, 0.4, P, det_score=low)
    assert len(trk.window) == 0  # below birth_score: never starts a track
    mixed = low.copy()
    mixed[0] = 0.9
    trk = track_windows(np.zeros(8, int), steps, xy, np.zeros(8), 1, 0.4, P, det_score=mixed)
    assert len(trk.window) == 1 and not np.isnan(trk.xy[0, :, 0]).any()
    assert trk.score[0] == pytest.approx(mixed.mean())


def test_crossing_candidates_are_resolved_by_max_iou() -> None:
    # two tracks close together; the Hungarian must pick the better overall pairing
    win = np.zeros(6, int)
    step = np.array([0, 0, 1, 1, 2, 2])
    xy = np.array([[0.0, 0.0], [0.6, 0.0], [0.0, 0.05], [0.6, 0.05], [0.0, 0.1], [0.6, 0.1]])
    trk = track_windows(win, step, xy, np.zeros(6), 1, 0.4, P)
    assert len(trk.window) == 2
    np.testing.assert_allclose(trk.xy[0, :3, 0], 0.0, atol=0.05)
    np.testing.assert_allclose(trk.xy[1, :3, 0], 0.6, atol=0.05)


# --- the whole window pipeline --------------------------------------------------------


def test_perceive_windows_shapes_dedupe_and_visibility() -> None:
    traj = crowd()
    windows = np.array([[0, 0], [0, 2], [4, 1], [3, 6]], dtype=np.int64)
    out = perceive_windows(traj, windows, P, seed=0)
    hts = body_heights(0, values_sha256(traj), traj.ped_ids, P)
    assert out.ego_heading.shape == (4, 8)
    assert out.vis_pixels.shape == (len(out.vis_window), 8)
    assert out.trk_xy.shape == (len(out.trk_window), 8, 2)
    assert (out.vis_ped != windows[out.vis_window, 0]).all()
    # visibility equals a direct render of that frame
    for v in range(0, len(out.vis_window), 7):
        w, p = out.vis_window[v], out.vis_ped[v]
        ego, start = windows[w]
        for k in range(8):
            row = start + k
            others = traj.xy[row].copy()
            others[ego] = np.nan
            r = render_view(traj.xy[row, ego], out.ego_heading[w, k], others, P, hts)
            assert out.vis_pixels[v, k] == r.visible[p]
    # windows 0 and 1 share frames 2..7: same detections there
    a = (out.det_window == 0) & (out.det_step >= 2)
    b = (out.det_window == 1) & (out.det_step <= 5)
    np.testing.assert_array_equal(out.det_xy[a], out.det_xy[b])
    np.testing.assert_array_equal(out.det_ped[a], out.det_ped[b])
    # a window alone gives the same result as among others
    alone = perceive_windows(traj, windows[2:3], P, seed=0)
    np.testing.assert_array_equal(alone.trk_xy, out.trk_xy[out.trk_window == 2])


def test_perceive_windows_rejects_windows_outside_the_file() -> None:
    with pytest.raises(ValueError, match="start row"):
        perceive_windows(crowd(), np.array([[0, 10]]), P, seed=0)


def test_params_to_dict_is_json_and_complete() -> None:
    d = P.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert PerceptionParams(**d) == P
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.focal_px = 1.0  # type: ignore[misc]


def test_perceive_windows_does_not_depend_on_window_order() -> None:
    traj = crowd()
    windows = np.array([[0, 0], [5, 3], [2, 6], [7, 1], [11, 4]], dtype=np.int64)
    perm = np.array([3, 0, 4, 2, 1])
    a = perceive_windows(traj, windows, P, seed=2)
    b = perceive_windows(traj, windows[perm], P, seed=2)
    np.testing.assert_array_equal(a.ego_heading[perm], b.ego_heading)
    for j, w in enumerate(perm):
        np.testing.assert_array_equal(a.trk_xy[a.trk_window == w], b.trk_xy[b.trk_window == j])
        np.testing.assert_array_equal(a.trk_id[a.trk_window == w], b.trk_id[b.trk_window == j])
        np.testing.assert_array_equal(a.vis_pixels[a.vis_window == w],
                                      b.vis_pixels[b.vis_window == j])
        np.testing.assert_array_equal(a.det_xy[a.det_window == w], b.det_xy[b.det_window == j])


def test_values_sha256_ignores_formatting_but_not_values():
    from t2fpv_bench.perception.identity import values_sha256
    from t2fpv_bench.raw import parse_split_text

    text = "0\t1\t1.5\t2.0\n0\t2\t3.0\t4.0\n10\t1\t1.6\t2.1\n"
    crlf = "10 1 1.60 2.100  \r\n0 2 3 4\r\n0 1 1.5 2\r\n"
    a, b = parse_split_text(text, "a.txt"), parse_split_text(crlf, "b.txt")
    assert a.sha256 != b.sha256
    assert values_sha256(a) == values_sha256(b)
    moved = parse_split_text(text.replace("1.6", "1.7"), "a.txt")
    renumbered = parse_split_text(text.replace("\t2\t", "\t3\t"), "a.txt")
    assert len({values_sha256(a), values_sha256(moved), values_sha256(renumbered)}) == 3


def test_association_does_not_depend_on_detection_order() -> None:
    win, step, xy, who = walkers_detections(windows=2)
    base = track_windows(win, step, xy, np.zeros(len(win)), 2, 0.4, P)
    perm = np.random.default_rng(3).permutation(len(win))
    shuffled = track_windows(win[perm], step[perm], xy[perm], np.zeros(len(win)), 2, 0.4, P)
    # the same tracks (as sets of points per window), whatever order the detector listed them
    def tracks(t):
        return sorted((int(w), tuple(np.round(p[:, 1], 3))) for w, p in zip(t.window, t.xy,
                                                                           strict=True))
    assert tracks(base) == tracks(shuffled)


def test_association_prefers_the_overlapping_detection_to_a_nearby_one() -> None:
    """A walker along y = 0 and, from step 3 on, a second detection 0.35 m to its side (a
    duplicate or a neighbour): the existing track keeps the detection that overlaps its
    prediction best, so its (Kalman-filtered) points stay on y = 0."""
    rows = [(0, k, 0.5 * k, 0.0) for k in range(8)]
    rows += [(0, k, 0.5 * k + 0.05, 0.35) for k in range(3, 8)]
    rng = np.random.default_rng(0)
    rows = [rows[i] for i in rng.permutation(len(rows))]
    a = np.array(rows)
    trk = track_windows(a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2:4],
                        np.zeros(len(a)), 1, 0.4, P)
    first = int(np.argmax(~np.isnan(trk.xy[:, 0, 0])))  # the track alive from step 0
    np.testing.assert_allclose(trk.xy[first, :, 1], 0.0, atol=1e-6)
    np.testing.assert_allclose(trk.xy[first, :, 0], 0.5 * np.arange(8), atol=0.2)  # filtered
