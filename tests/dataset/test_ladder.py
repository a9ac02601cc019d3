"""The ablation ladder's rungs (fov, occlusion, detector) on hand-made scenes and perceptions."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from t2fpv_bench.dataset.assemble import assemble_sim
from t2fpv_bench.dataset.ladder import (
    LADDER,
    assemble_rung,
    detection_points,
    visible_steps,
)
from t2fpv_bench.perception import perceive_windows, scene_headings
from t2fpv_bench.perception.params import PerceptionParams
from t2fpv_bench.raw import RawTrajectories

T = 24  # frames: windows may start at rows 0 .. 4


def _walkers(starts: list[tuple[float, float]], name: str = "zara1/test/crowds_zara01.txt"
             ) -> RawTrajectories:
    """Everybody walks along +x at 0.4 m per frame from ``starts`` (ego first), all T frames."""
    t = np.arange(T, dtype=float)
    xy = np.stack([np.stack([x + 0.4 * t, np.full(T, y)], 1) for x, y in starts], 1)
    return RawTrajectories(name, "0" * 64, np.arange(T) * 10, np.arange(1, len(starts) + 1), xy)


def _fake(pixels: dict[int, list[int]], in_image: dict[int, list[float]],
          dets: list[tuple[int, int, int, float]]) -> SimpleNamespace:
    """A WindowPerception of window 0: visibility rows per column, detections (step, ped,
    x, heading) at (x, 0); ped -1 is clutter."""
    cols = sorted(pixels)
    return SimpleNamespace(
        ego_heading=np.zeros((1, 8)),
        vis_window=np.zeros(len(cols), np.int64),
        vis_ped=np.array(cols, np.int64),
        vis_pixels=np.array([pixels[c] for c in cols], np.int32).reshape(-1, 8),
        vis_in_image=np.array([in_image[c] for c in cols], float).reshape(-1, 8),
        det_window=np.zeros(len(dets), np.int64),
        det_step=np.array([d[0] for d in dets], np.int64),
        det_ped=np.array([d[1] for d in dets], np.int64),
        det_xy=np.array([[d[2], 0.0] for d in dets], float).reshape(-1, 2),
        det_heading=np.array([d[3] for d in dets], float),
    )


def test_ladder_order():
    assert LADDER == ("bev", "fov", "occlusion", "detector", "sim")


def test_rung_rules_on_a_hand_made_perception():
    traj = _walkers([(0, 0), (4, 0), (8, 0), (6, 3)])
    windows = np.array([[0, 0]])
    heading = np.zeros((T, 4))
    pixels = {1: [900] * 8,
              2: [0, 0, 150, 150, 0, 0, 0, 0],       # hidden but in 2 frames: not in occlusion
              3: [120, 120, 120, 99, 0, 0, 0, 120]}  # visible in 4 frames
    # col 3: in view at step 3 (area 100) but 99 px visible; at step 0 the 120 drawn pixels
    # count although the area is 99 (edge pixels), so fov never sees less than occlusion
    in_image = {1: [900.0] * 8, 2: [400.0] * 8, 3: [99.0, 130, 130, 100.0, 50, 0, 0, 130]}
    dets = [(0, 1, 0.3, 1.0), (1, 1, 0.3, 1.0), (1, -1, 5.0, 0.0), (5, 1, -0.2, 2.0),
            (0, 3, 0.1, 0.5), (2, 3, 0.1, 0.5), (3, 3, 0.1, 0.5), (7, 2, 9.0, 0.0),
            (6, -1, 2.0, 0.0)]
    perc = _fake(pixels, in_image, dets)
    fov = assemble_rung("fov", traj, windows, perc, heading)
    occ = assemble_rung("occlusion", traj, windows, perc, heading)
    det = assemble_rung("detector", traj, windows, perc, heading)
    assert fov.agent_id.tolist() == [1, 2, 3, 4]
    assert occ.agent_id.tolist() == [1, 2, 4]  # col 2 hidden behind col 1
    assert det.agent_id.tolist() == [1, 2, 4]
    assert fov.valid[3].tolist() == [True, True, True, True, False, False, False, True]
    assert occ.valid[2].tolist() == [True, True, True, False, False, False, False, True]
    # GT exactly where seen, NaN elsewhere; the GT heading where seen
    for sc in (fov, occ):
        seen = sc.valid[1:]
        np.testing.assert_array_equal(sc.obs[1:][seen], sc.gt_hist[1:][seen])
        assert np.isnan(sc.obs[1:][~seen]).all() and np.isnan(sc.heading[1:][~seen]).all()
        assert (sc.heading[1:][seen] == 0).all()
    # detector: its own detections of that pedestrian only (clutter and col 2's one ignored)
    assert det.valid[1].tolist() == [True, True, False, False, False, True, False, False]
    np.testing.assert_allclose(det.obs[1, [0, 1, 5], 0], [0.3, 0.3, -0.2])
    assert det.heading[1, 5] == 2.0
    assert det.valid[2].tolist() == [True, False, True, True, False, False, False, False]
    np.testing.assert_array_equal(det.gt_hist, occ.gt_hist)
    np.testing.assert_array_equal(det.gt_fut, occ.gt_fut)


def test_detector_keeps_rows_with_three_detections():
    traj = _walkers([(0, 0), (4, 0)])
    perc = _fake({1: [900] * 8}, {1: [900.0] * 8}, [(0, 1, 4.0, 0.0), (3, 1, 5.2, 0.0)])
    sc = assemble_rung("detector", traj, np.array([[0, 0]]), perc, np.zeros((T, 2)))
    assert sc.agent_id.tolist() == [1]  # two detections: dropped (k = 3)
    xy, hd, found = detection_points(traj, perc, np.array([0]), np.array([1]))
    assert found[0].tolist() == [True, False, False, True, False, False, False, False]
    assert xy.shape == (1, 8, 2) and np.isnan(xy[0, 1]).all() and hd[0, 3] == 0.0


def test_unknown_rung():
    with pytest.raises(ValueError, match="unknown ladder rung 'sim'"):
        visible_steps("sim", _fake({}, {}, []))


@pytest.fixture(scope="module")
def queue():
    """A queue along the ego's line of sight: col 1 at 4 m hides col 2 at 8 m; col 3 to the
    side is visible; col 4 walks behind the ego (out of view)."""
    traj = _walkers([(0, 0), (4, 0), (8, 0), (6, 2.5), (-5, 0)])
    windows = np.array([[0, 0], [0, 4]])
    params = PerceptionParams()
    perc = perceive_windows(traj, windows, params, 0)
    return traj, windows, perc, scene_headings(traj, params)


def test_a_pedestrian_behind_another_is_in_fov_but_not_in_occlusion(queue):
    traj, windows, perc, heading = queue
    fov = assemble_rung("fov", traj, windows, perc, heading)
    occ = assemble_rung("occlusion", traj, windows, perc, heading)
    det = assemble_rung("detector", traj, windows, perc, heading)
    assert fov.agent_id.tolist() == [1, 2, 3, 4] * 2
    assert occ.agent_id.tolist() == [1, 2, 4] * 2
    assert fov.valid.all() and occ.valid.all()
    np.testing.assert_array_equal(fov.obs, fov.gt_hist)
    # the detector sees the two visible people with noise, under their own identity
    assert set(det.agent_id.tolist()) <= {1, 2, 4}
    rows = ~det.is_ego
    assert rows.any()
    err = np.linalg.norm(det.obs[rows] - det.gt_hist[rows], axis=-1)[det.valid[rows]]
    assert (err > 0).all() and err.mean() < 3.0


def test_the_perception_without_tracker_changes_nothing_else(queue):
    from t2fpv_bench.perception import observe_windows

    traj, windows, perc, heading = queue
    bare = observe_windows(traj, windows, PerceptionParams(), 0)
    assert not hasattr(bare, "trk_window")
    for name in ("vis_pixels", "vis_in_image", "det_xy", "det_ped", "det_heading"):
        np.testing.assert_array_equal(getattr(bare, name), getattr(perc, name))
    # the un-occluded area is at least the visible pixel count, up to edge pixels
    assert (perc.vis_in_image >= perc.vis_pixels - 0.05 * perc.vis_pixels - 40).all()


def test_ladder_facts_on_real_windows(raw_dir):
    """fov rows and points are supersets of occlusion's; detector rows a subset; GT exact."""
    from t2fpv_bench.dataset.windows import ego_windows
    from t2fpv_bench.raw import read_split_file, split_files

    path = split_files(raw_dir, "zara1", "test")[0]
    traj = read_split_file(path, path.relative_to(raw_dir).as_posix())
    windows = ego_windows(traj)[::25][:80]
    params = PerceptionParams()
    perc = perceive_windows(traj, windows, params, 0)
    heading = scene_headings(traj, params)
    fov, occ, det = (assemble_rung(r, traj, windows, perc, heading)
                     for r in ("fov", "occlusion", "detector"))
    sim = assemble_sim(traj, windows, perc)

    def keyed(sc):
        scene = np.repeat(np.arange(sc.num_scenes), np.diff(sc.scene_start))
        return {(int(s), int(a)): i for i, (s, a) in enumerate(zip(scene, sc.agent_id,
                                                                    strict=True))}

    kf, ko, kd, ks = keyed(fov), keyed(occ), keyed(det), keyed(sim)
    assert set(ko) <= set(kf) and set(kd) <= set(ko) and set(ks) <= set(ko)
    assert len(kf) > len(ko) > len(kd) > len(windows)
    for key, i in ko.items():
        j = kf[key]
        assert (fov.valid[j] >= occ.valid[i]).all()
    for sc in (fov, occ):
        np.testing.assert_array_equal(sc.obs[sc.valid], sc.gt_hist[sc.valid])
        assert sc.valid[~sc.is_ego].sum(axis=1).min() >= 3
    assert det.valid[~det.is_ego].sum(axis=1).min() >= 3
    for key, i in kd.items():
        np.testing.assert_array_equal(det.gt_fut[i], occ.gt_fut[ko[key]])
    # every rung has the same egos
    for sc in (fov, occ, det, sim):
        np.testing.assert_array_equal(sc.obs[sc.is_ego], fov.obs[fov.is_ego])
