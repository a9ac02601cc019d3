"""Error diagnostics on a hand-made scene with one right and one wrong identity."""

from __future__ import annotations

import numpy as np
import pytest

from t2fpv_bench.card.diagnostics import split_diagnostics
from t2fpv_bench.raw import RawTrajectories


def test_wrong_identity_and_signed_radial_error() -> None:
    t = np.arange(20)
    xy = np.full((20, 4, 2), np.nan)
    xy[:, 0] = np.stack([0.1 * t, np.zeros(20)], 1)  # ego, id 1
    xy[:, 1] = np.stack([0.1 * t + 4.0, np.zeros(20)], 1)  # id 2, 4 m ahead
    xy[:, 2] = np.stack([0.1 * t + 4.0, np.full(20, 1.0)], 1)  # id 3, beside id 2
    xy[:, 3] = np.stack([0.1 * t + 12.0, np.zeros(20)], 1)  # id 4, 12 m ahead
    traj = RawTrajectories("f.txt", "ab" * 32, t * 10, np.array([1, 2, 3, 4]), xy)
    gt = xy[:8, [0, 1, 3]].transpose(1, 0, 2)  # ego, id 2, id 4
    obs = gt.copy()
    obs[1] = xy[:8, 2] + 0.05  # matched to id 2, but follows id 3
    obs[2, :, 0] += 0.6  # id 4 seen 0.6 m too far
    valid = np.ones((3, 8), bool)
    valid[2, [0, 7]] = False
    obs[2, [0, 7]] = np.nan
    arrays = {"scene_start": np.array([0, 3]), "obs": obs.astype(np.float32),
              "valid": valid, "gt_hist": gt.astype(np.float32),
              "is_ego": np.array([True, False, False]), "file_index": np.zeros(3, np.int32),
              "window_start": np.zeros(3, np.int64), "ego_id": np.ones(3, np.int64),
              "agent_id": np.array([1, 2, 4])}
    d = split_diagnostics(arrays, [traj])
    assert d["wrong_identity_share"] == pytest.approx(0.5)
    assert d["wrong_identity_error_share"] > 0.5
    assert d["loc_error_observed"] == pytest.approx(0.6, abs=1e-5)
    assert d["loc_error_missing_before"] == pytest.approx(0.6, abs=1e-5)  # extrapolated
    assert d["loc_error_missing_between"] is None
    far = [b for b in d["error_by_distance"] if b["lo"] == 10.0][0]
    assert far["points"] == 6 and far["radial_signed"] == pytest.approx(0.6, abs=1e-5)
    assert far["lateral_abs"] == pytest.approx(0.0, abs=1e-5)


def test_source_identity_share_counts_only_tracks_of_someone_else() -> None:
    # two people 0.3 m apart: the right person's detections, 0.25 m off toward the neighbour,
    # are nearer the neighbour (the nearest-GT test calls the row wrong); the tracker's source
    # identity says the row is the person's own
    t = np.arange(20)
    xy = np.full((20, 3, 2), np.nan)
    xy[:, 0] = np.stack([0.1 * t, np.zeros(20)], 1)  # ego, id 1
    xy[:, 1] = np.stack([0.1 * t + 5.0, np.zeros(20)], 1)  # id 2
    xy[:, 2] = np.stack([0.1 * t + 5.0, np.full(20, 0.3)], 1)  # id 3, beside id 2
    traj = RawTrajectories("f.txt", "ab" * 32, t * 10, np.array([1, 2, 3]), xy)
    gt = xy[:8, [0, 1, 2]].transpose(1, 0, 2)
    obs = gt.copy()
    obs[1, :, 1] += 0.25  # id 2 seen nearer id 3
    arrays = {"scene_start": np.array([0, 3]), "obs": obs.astype(np.float32),
              "valid": np.ones((3, 8), bool), "gt_hist": gt.astype(np.float32),
              "is_ego": np.array([True, False, False]), "file_index": np.zeros(3, np.int32),
              "window_start": np.zeros(3, np.int64), "ego_id": np.ones(3, np.int64),
              "agent_id": np.array([1, 2, 3])}
    d = split_diagnostics(arrays, [traj], own_points=np.array([8, 8, 4]))
    assert d["wrong_identity_share"] == pytest.approx(0.5)  # row id 2 by nearest GT
    assert d["wrong_source_share"] == pytest.approx(0.5)  # row id 3: 4 of 8 points its own
    assert "wrong_source_share" not in split_diagnostics(arrays, [traj])
    d = split_diagnostics(arrays, [traj], own_points=np.array([8, 8, 5]))
    assert d["wrong_source_share"] == 0.0 and d["wrong_source_error_share"] == 0.0


def _two_neighbours_scene(n_nearer_other: int, n_valid: int = 8) -> dict[str, np.ndarray]:
    """An ego (id 1), id 2 and, 1 m beside it, id 3; the detection row of id 2 has ``n_valid``
    observed points of which the first ``n_nearer_other`` lie on id 3 (the rest on id 2)."""
    t = np.arange(20)
    xy = np.full((20, 3, 2), np.nan)
    xy[:, 0] = np.stack([0.1 * t, np.zeros(20)], 1)
    xy[:, 1] = np.stack([0.1 * t + 5.0, np.zeros(20)], 1)
    xy[:, 2] = np.stack([0.1 * t + 5.0, np.ones(20)], 1)
    gt = xy[:8, [0, 1]].transpose(1, 0, 2)
    obs = gt.copy()
    obs[1, :n_nearer_other] = xy[:n_nearer_other, 2] + [0.0, -0.1]
    valid = np.ones((2, 8), bool)
    valid[1, n_valid:] = False
    obs[1, n_valid:] = np.nan
    arrays = {"scene_start": np.array([0, 2]), "obs": obs.astype(np.float32),
              "valid": valid, "gt_hist": gt.astype(np.float32),
              "is_ego": np.array([True, False]), "file_index": np.zeros(2, np.int32),
              "window_start": np.zeros(2, np.int64), "ego_id": np.ones(2, np.int64),
              "agent_id": np.array([1, 2])}
    traj = RawTrajectories("f.txt", "ab" * 32, t * 10, np.array([1, 2, 3]), xy)
    return {"arrays": arrays, "trajs": [traj]}


@pytest.mark.parametrize(("nearer_other", "n_valid", "wrong"),
                         [(4, 8, 0.0), (5, 8, 1.0), (3, 6, 0.0), (4, 6, 1.0), (0, 8, 0.0)])
def test_a_row_is_wrong_only_with_more_than_half_its_points_nearer_someone_else(
        nearer_other: int, n_valid: int, wrong: float) -> None:
    scene = _two_neighbours_scene(nearer_other, n_valid)
    d = split_diagnostics(scene["arrays"], scene["trajs"])
    assert d["wrong_identity_share"] == wrong


def test_the_ego_is_never_the_nearest_other_pedestrian() -> None:
    # id 2 walks 1 m ahead of the ego; its detections lie 0.4 m ahead of the ego (nearer the
    # ego's GT than id 2's): still id 2's row, seen 0.6 m too near
    t = np.arange(20)
    xy = np.full((20, 3, 2), np.nan)
    xy[:, 0] = np.stack([0.1 * t, np.zeros(20)], 1)  # ego, id 1
    xy[:, 1] = np.stack([0.1 * t + 1.0, np.zeros(20)], 1)  # id 2
    xy[:, 2] = np.stack([0.1 * t + 3.0, np.full(20, 5.0)], 1)  # id 3, far to the side
    traj = RawTrajectories("f.txt", "ab" * 32, t * 10, np.array([1, 2, 3]), xy)
    gt = xy[:8, [0, 1]].transpose(1, 0, 2)
    obs = gt.copy()
    obs[1, :, 0] -= 0.6
    arrays = {"scene_start": np.array([0, 2]), "obs": obs.astype(np.float32),
              "valid": np.ones((2, 8), bool), "gt_hist": gt.astype(np.float32),
              "is_ego": np.array([True, False]), "file_index": np.zeros(2, np.int32),
              "window_start": np.zeros(2, np.int64), "ego_id": np.ones(2, np.int64),
              "agent_id": np.array([1, 2])}
    d = split_diagnostics(arrays, [traj])
    assert d["wrong_identity_share"] == 0.0
    assert d["loc_error_observed"] == pytest.approx(0.6, abs=1e-5)
    near = [b for b in d["error_by_distance"] if b["lo"] == 0.0][0]
    assert near["points"] == 8 and near["radial_signed"] == pytest.approx(-0.6, abs=1e-5)
