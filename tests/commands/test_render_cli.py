"""`t2fpv-bench render` on a real raw file: the PNG, the JSON summary, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from t2fpv_bench.cli import main
from t2fpv_bench.dataset.windows import ego_windows
from t2fpv_bench.raw import read_split_file

FILE = "zara1/test/crowds_zara01.txt"


#: An (ego id, frame id) whose window ends at that frame and where the ego sees three people and
#: detects two of them (found by rendering a few windows of the file).
CASE = (9, 250)


@pytest.fixture(scope="module")
def case(raw_dir: Path) -> tuple[int, int]:
    """:data:`CASE`, checked to be the last observed frame of one of the ego's windows."""
    traj = read_split_file(raw_dir / FILE, FILE)
    ends = {(int(traj.ped_ids[e]), int(traj.frames[s + 7])) for e, s in ego_windows(traj)}
    assert CASE in ends
    return CASE


def test_render_writes_png_and_json(raw_dir: Path, tmp_path: Path, case, capsys) -> None:
    ego, frame = case
    out = tmp_path / "view.png"
    rc = main(["render", "--raw", str(raw_dir), "--file", "crowds_zara01.txt", "--ego",
               str(ego), "--frame", str(frame), "--out", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ego"] == ego and summary["frame"] == frame
    assert summary["file"] == FILE
    # the tracks use the noise the dataset uses for this file: fold zara1's train split estimate
    from t2fpv_bench.card.kalman_fit import read_fold_noise
    from t2fpv_bench.perception import PerceptionParams

    _, record = read_fold_noise(raw_dir, "zara1", PerceptionParams(), 0)
    assert summary["kalman_noise"] == json.loads(json.dumps({"fold": "zara1", **record}))
    img = cv2.imread(str(out))
    assert img.shape == (480, 640 + 480, 3)
    assert len(summary["visible_pixels"]) == 3  # this ego sees three pedestrians
    assert len(summary["detections"]) == 3  # and detects all three (detector v2): the loop
    # below has work
    # every detected pedestrian is drawn in the segmentation with a box inside the image
    for det in summary["detections"]:
        x0, y0, x1, y1 = det["box"]
        assert 0 <= x0 <= x1 < 640 and 0 <= y0 <= y1 < 480
        if det["ped_id"] is not None:
            assert summary["visible_pixels"][str(det["ped_id"])] > 0
    # the segmentation panel is not blank where pedestrians are visible
    seg = img[:, :640]
    assert np.count_nonzero((seg != 40).any(axis=2)) >= sum(summary["visible_pixels"].values())
    assert [p.name for p in tmp_path.iterdir()] == ["view.png"]  # no temp file left


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--file", "nope.txt", "--ego", "1", "--frame", "0"], "no raw split file named"),
        (["--file", FILE, "--ego", "999999", "--frame", "0"], "no pedestrian 999999"),
        (["--file", FILE, "--ego", "1", "--frame", "3"], "no frame 3"),
        (["--file", FILE, "--ego", "1", "--frame", "9010"], "not present at frame 9010"),
    ],
)
def test_render_errors_are_one_line(raw_dir: Path, tmp_path: Path, capsys, args,
                                    message) -> None:
    out = tmp_path / "x.png"
    rc = main(["render", "--raw", str(raw_dir), *args, "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()
