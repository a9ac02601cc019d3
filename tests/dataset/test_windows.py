"""Window counting: 20-frame windows at every frame step, >= 2 full-track agents, one ego each."""

from __future__ import annotations

import numpy as np
import pytest

from t2fpv_bench.dataset.windows import agents_in_window, ego_windows, full_track_mask
from t2fpv_bench.raw import (
    FOLDS,
    RawTrajectories,
    parse_split_text,
    read_split_file,
    split_files,
)


def _traj(present: np.ndarray, ped_ids=None) -> RawTrajectories:
    t, p = present.shape
    xy = np.where(present[..., None], np.arange(t)[:, None, None] * 1.0, np.nan)
    xy = np.broadcast_to(xy, (t, p, 2)).copy()
    ids = np.arange(1, p + 1) if ped_ids is None else np.asarray(ped_ids)
    return RawTrajectories("x.txt", "0" * 64, np.arange(t) * 10, ids, xy)


def test_counts_by_hand():
    # 25 frames: ped A all frames, B frames 0..21, C frames 3..24, D only 10 frames
    present = np.zeros((25, 4), bool)
    present[:, 0] = True
    present[0:22, 1] = True
    present[3:25, 2] = True
    present[5:15, 3] = True
    traj = _traj(present, ped_ids=[7, 3, 9, 5])
    w = ego_windows(traj)
    # window starts 0..5 (25 - 20 + 1 = 6); A full in all; B full for starts 0..2; C for 3..5
    expected = [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2),
                (0, 3), (2, 3), (0, 4), (2, 4), (0, 5), (2, 5)]
    assert [tuple(r) for r in w.tolist()] == expected
    assert agents_in_window(traj, 3).tolist() == [0, 2]


def test_window_needs_two_agents_and_gaps_break_full_track():
    present = np.zeros((22, 3), bool)
    present[:, 0] = True
    present[:, 1] = True
    present[10, 1] = False  # a gap: B is not present in all 20 frames of any window
    present[3:, 2] = True  # C starts too late for a 20-frame window
    w = ego_windows(_traj(present))
    assert len(w) == 0
    assert full_track_mask(present).shape == (3, 3)


def test_short_file_has_no_windows():
    assert ego_windows(_traj(np.ones((19, 3), bool))).shape == (0, 2)


def test_order_is_start_then_agent_id():
    # ids appear in the file as 11, 2, 5 (and frames out of order): neither file order nor
    # first appearance is id order, so only a sort by (start, id) gives the expected rows
    rows = [(f, pid) for f in [*range(10, 21), *range(0, 10)] for pid in (11, 2, 5)]
    text = "".join(f"{f * 10}\t{pid}\t{pid * 0.5}\t{f * 0.1}\n" for f, pid in rows)
    traj = parse_split_text(text, "x.txt")
    w = ego_windows(traj)
    got = [(int(traj.frames[s]), int(traj.ped_ids[c])) for c, s in w.tolist()]
    assert got == [(0, 2), (0, 5), (0, 11), (10, 2), (10, 5), (10, 11)]


@pytest.mark.parametrize("fold,expected", [("eth", 181), ("hotel", 1053), ("univ", 24334)])
def test_test_split_num_ego_matches_paper_table_iv(raw_dir, fold, expected):
    files = split_files(raw_dir, fold, "test")
    assert sum(len(ego_windows(read_split_file(p))) for p in files) == expected


def test_zara_counts(raw_dir):
    counts = {f: sum(len(ego_windows(read_split_file(p))) for p in split_files(raw_dir, f, "test"))
              for f in FOLDS if f.startswith("zara")}
    # paper Table IV says 5,939 and 17,608: the rule that reproduces eth/hotel/univ gives these
    assert counts == {"zara1": 2253, "zara2": 5833}
