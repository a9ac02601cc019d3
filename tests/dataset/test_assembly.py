"""Scene assembly on hand-made scenes where the right answer is known."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from t2fpv_bench.card.split_card import split_card
from t2fpv_bench.dataset.assemble import (
    assemble_bev,
    assemble_sim,
    concat_scenes,
    gt_candidates,
    match_tracks,
)
from t2fpv_bench.raw import RawTrajectories

T = 21  # frames; windows can start at rows 0 and 1


def _scene() -> RawTrajectories:
    """ego (id 1), G1 (id 2, y=0), G2 (id 3, y=3), G3 (id 4, full, barely visible),
    G4 (id 5, visible but leaves before the window ends)."""
    t = np.arange(T, dtype=float)
    xy = np.full((T, 5, 2), np.nan)
    xy[:, 0] = np.stack([t, np.full(T, -5.0)], 1)
    xy[:, 1] = np.stack([t, np.zeros(T)], 1)
    xy[:, 2] = np.stack([t, np.full(T, 3.0)], 1)
    xy[:, 3] = np.stack([t, np.full(T, 8.0)], 1)
    xy[:15, 4] = np.stack([t[:15], np.full(15, 6.0)], 1)
    return RawTrajectories("eth/test/x.txt", "0" * 64, np.arange(T) * 10 + 100,
                           np.array([1, 2, 3, 4, 5]), xy)


def _perception(traj, windows, tracks, pixels):
    """tracks: list of (window, id, xy[8,2] with NaN); pixels: {(window, col): [8 ints]}."""
    w_n = len(windows)
    keys = sorted(pixels)
    return SimpleNamespace(
        ego_heading=np.full((w_n, 8), 0.5),
        vis_window=np.array([k[0] for k in keys], np.int64),
        vis_ped=np.array([k[1] for k in keys], np.int64),
        vis_pixels=np.array([pixels[k] for k in keys], np.int32).reshape(-1, 8),
        trk_window=np.array([tr[0] for tr in tracks], np.int64),
        trk_id=np.array([tr[1] for tr in tracks], np.int64),
        trk_xy=np.array([tr[2] for tr in tracks], float).reshape(-1, 8, 2),
        trk_heading=np.full((len(tracks), 8), 0.25),
    )


def _gt(traj, col, start=0):
    return traj.xy[start:start + 8, col]


def test_gt_candidate_rule():
    traj = _scene()
    windows = np.array([[0, 0]])
    pix = {
        (0, 0): [500] * 8,  # the ego itself: never a candidate
        (0, 1): [200] * 8,  # G1: visible everywhere
        (0, 2): [100, 100, 100, 99, 99, 0, 0, 0],  # G2: >= 100 px in exactly 3 frames
        (0, 3): [100, 100, 99, 99, 99, 99, 99, 99],  # G3: only 2 frames
        (0, 4): [300] * 8,  # G4: visible but not present in all 20 frames
    }
    p = _perception(traj, windows, [], pix)
    cand = gt_candidates(traj, windows, p.vis_window, p.vis_ped, p.vis_pixels)
    assert cand.tolist() == [False, True, True, False, False]


def test_matching_is_optimal_not_greedy_and_order_free():
    traj = _scene()
    g1, g2 = _gt(traj, 1), _gt(traj, 2)
    ta = g1 + [0.0, 1.0]  # cost G1-Ta 1, G2-Ta 2
    tb = g1 + [0.0, -2.0]  # cost G1-Tb 2, G2-Tb 5
    # greedy nearest would pair G1-Ta (1) then G2-Tb (5) = 6; optimum G1-Tb + G2-Ta = 4
    g, t = match_tracks(np.array([0, 0]), np.stack([g1, g2]), np.array([0, 0]),
                        np.stack([ta, tb]), 1)
    assert sorted(zip(g.tolist(), t.tolist(), strict=True)) == [(0, 1), (1, 0)]
    # swapping the order of GT and of tracks gives the same pairs
    g, t = match_tracks(np.array([0, 0]), np.stack([g2, g1]), np.array([0, 0]),
                        np.stack([tb, ta]), 1)
    assert sorted(zip(g.tolist(), t.tolist(), strict=True)) == [(0, 1), (1, 0)]


def test_matching_stays_within_windows():
    traj = _scene()
    g1 = _gt(traj, 1)
    # window 0 has a GT but its only track is in window 1 -> no match across windows
    g, t = match_tracks(np.array([0, 1]), np.stack([g1, g1]), np.array([1]),
                        np.stack([g1]), 2)
    assert g.tolist() == [1] and t.tolist() == [0]


def test_assemble_sim_scene():
    traj = _scene()
    windows = np.array([[0, 0], [0, 1]])
    g1, g2 = _gt(traj, 1), _gt(traj, 2)
    ta = g2 + [0.1, 0.0]
    ta[[1, 4, 6]] = np.nan  # 5 valid points
    tb = g1 + [0.0, 0.2]
    tb[[0, 2, 3, 5, 7]] = np.nan  # exactly 3 valid points: kept
    tc = g1.copy()
    tc[2:] = np.nan  # 2 valid points, exactly on G1: dropped (k = 3)
    td = _gt(traj, 1, start=1) + [0.0, 0.3]  # window 1: one track, matched to G1
    pix = {(0, 1): [200] * 8, (0, 2): [200] * 8, (1, 1): [200] * 8, (1, 2): [200] * 8}
    tracks = [(0, 10, ta), (0, 11, tb), (0, 12, tc), (1, 20, td)]
    sc = assemble_sim(traj, windows, _perception(traj, windows, tracks, pix))
    assert sc.scene_start.tolist() == [0, 3, 5]
    assert sc.is_ego.tolist() == [True, False, False, True, False]
    assert sc.agent_id.tolist() == [1, 2, 3, 1, 2]  # ego, then by pedestrian id
    # ego: perfect history, valid everywhere, camera heading
    np.testing.assert_allclose(sc.obs[0], _gt(traj, 0))
    assert sc.valid[0].all() and np.allclose(sc.heading[0], 0.5)
    # G1 <- tb (raw obs kept with NaN where missing), G2 <- ta
    np.testing.assert_allclose(sc.obs[1], tb.astype(np.float32), equal_nan=True)
    assert sc.valid[1].tolist() == [False, True, False, False, True, False, True, False]
    assert np.isnan(sc.heading[1][~sc.valid[1]]).all()
    assert np.allclose(sc.heading[1][sc.valid[1]], 0.25)
    np.testing.assert_allclose(sc.obs[2], ta.astype(np.float32), equal_nan=True)
    np.testing.assert_allclose(sc.gt_hist[2], g2)
    np.testing.assert_allclose(sc.gt_fut[2], traj.xy[8:20, 2])
    np.testing.assert_allclose(sc.gt_hist[4], _gt(traj, 1, start=1))
    np.testing.assert_allclose(sc.gt_fut[3], traj.xy[9:21, 0])
    # the card: fpv error = missing / (8 * dets), det ADE from the filled history
    card = split_card({"obs": sc.obs, "valid": sc.valid, "gt_hist": sc.gt_hist,
                       "is_ego": sc.is_ego})
    assert card["num_ego"] == 2 and card["num_dets"] == 3
    assert card["fpv_error_rate"] == (5 + 3 + 0) / 24
    assert abs(card["det_hist_ade"] - (0.2 + 0.1 + 0.3) / 3) < 1e-6


def test_assemble_bev_scene_and_card():
    traj = _scene()
    windows = np.array([[0, 0], [2, 0], [1, 1]])
    heading = np.tile(np.arange(5.0), (T, 1))
    sc = assemble_bev(traj, windows, heading)
    # full-track pedestrians in both windows: cols 0, 1, 2, 3 (G4 leaves early)
    assert np.diff(sc.scene_start).tolist() == [4, 4, 4]
    assert sc.agent_id.tolist() == [1, 2, 3, 4, 3, 1, 2, 4, 2, 1, 3, 4]
    assert sc.is_ego.tolist() == [True, False, False, False] * 3
    assert sc.valid.all()
    np.testing.assert_allclose(sc.obs, sc.gt_hist)
    np.testing.assert_allclose(sc.heading[4], 2.0)
    np.testing.assert_allclose(sc.gt_hist[8], _gt(traj, 1, start=1))
    card = split_card({"obs": sc.obs, "valid": sc.valid, "gt_hist": sc.gt_hist,
                       "is_ego": sc.is_ego})
    assert card == {"num_ego": 3, "num_dets": 9, "dets_per_ego": 3.0, "det_hist_ade": 0.0,
                    "fpv_error_rate": 0.0}
    # select / concat keep whole scenes
    both = concat_scenes([sc.select(np.array([2])), sc.select(np.array([0]))])
    assert both.agent_id.tolist() == [2, 1, 3, 4, 1, 2, 3, 4]
    assert both.scene_start.tolist() == [0, 4, 8]


def test_matching_cost_is_mean_distance_not_mean_squared_distance():
    traj = _scene()
    g1 = _gt(traj, 1)
    steady = g1 + [0.0, 2.0]  # 2 m off at every step: mean distance 2, mean squared 4
    jump = g1.copy()
    jump[3, 1] += 12.0  # exact but one 12 m outlier: mean distance 1.5, mean squared 18
    g, t = match_tracks(np.array([0]), g1[None], np.array([0, 0]), np.stack([steady, jump]), 1)
    assert (g.tolist(), t.tolist()) == ([0], [1])  # mean squared distance would pick `steady`
