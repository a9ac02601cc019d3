"""The ablation ladder end to end on a tiny raw tree: datasets, scores, files, resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.dataset import Dataset, verify_dataset
from t2fpv_bench.dataset.format import LADDER
from t2fpv_bench.errors import BenchError, DatasetError
from t2fpv_bench.evaluation import evaluate, predict
from t2fpv_bench.grid import ablation

FOLDS = ["eth", "zara1"]


@pytest.fixture(scope="module")
def ladder(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    from tests.support import write_tiny_raw

    root = tmp_path_factory.mktemp("ladder")
    raw = write_tiny_raw(root / "raw", peds=7, frames=32)
    result = ablation.ablate(raw, root / "out", folds=FOLDS, progress=False,
                             tracking_windows=0)
    return raw, root / "out", result


def test_every_rung_is_an_ordinary_dataset(ladder):
    _, out, result = ladder
    assert [r["rung"] for r in result["rungs"]] == list(LADDER)
    for r in result["rungs"]:
        ds = Dataset.open(out / r["rung"])
        assert ds.source == r["rung"] and ds.content_hash == r["dataset"]["content_hash"]
        assert verify_dataset(out / r["rung"]) == []
        assert not r["dataset"]["reused"]
    assert sorted(p.name for p in out.iterdir()) == sorted([*LADDER, *ablation.RESULT_FILES])


def test_rows_and_points_follow_the_ladder(ladder):
    _, out, _ = ladder
    splits = {r: Dataset.open(out / r).split("eth", "test").arrays for r in LADDER}

    def keys(a):
        return {(int(w), int(e), int(g)) for w, e, g, d in
                zip(a["window_start"], a["ego_id"], a["agent_id"], ~a["is_ego"], strict=True)
                if d}

    k = {r: keys(a) for r, a in splits.items()}
    assert k["occlusion"] <= k["fov"] <= k["bev"]
    assert k["detector"] <= k["occlusion"] and k["sim"] <= k["occlusion"]
    for r in ("bev", "fov", "occlusion"):  # GT points exactly, where valid
        a = splits[r]
        np.testing.assert_array_equal(a["obs"][a["valid"]], a["gt_hist"][a["valid"]])
    assert splits["bev"]["valid"].all()
    det = splits["detector"]
    rows = ~det["is_ego"]
    assert rows.any() and not np.array_equal(det["obs"][rows][det["valid"][rows]],
                                             det["gt_hist"][rows][det["valid"][rows]])
    # the same egos everywhere
    for a in splits.values():
        np.testing.assert_array_equal(a["obs"][a["is_ego"]],
                                      splits["bev"]["obs"][splits["bev"]["is_ego"]])


def test_the_table_steps_and_common_rows(ladder):
    _, out, result = ladder
    by = {r["rung"]: r["folds"] for r in result["rungs"]}
    assert list(by["bev"]) == [*FOLDS, "average"]
    for g in [*FOLDS, "average"]:
        assert by["bev"][g]["step"]["min_ade"] is None
        assert by["bev"][g]["fpv_error_rate"] == 0.0
        common = {by[r][g]["common_dets"] for r in LADDER}
        assert len(common) == 1 and common.pop() > 0
        for prev, rung in zip(LADDER, LADDER[1:], strict=False):
            step = by[rung][g]["step"]
            for key in ("det_min_ade", "common_det_min_ade", "min_ade", "fpv_error_rate"):
                assert step[key] == pytest.approx(by[rung][g][key] - by[prev][g][key])
    avg = by["sim"]["average"]
    assert avg["det_min_ade"] == pytest.approx(np.mean([by["sim"][f]["det_min_ade"]
                                                        for f in FOLDS]))
    assert avg["num_dets"] == sum(by["sim"][f]["num_dets"] for f in FOLDS)
    assert json.loads((out / "ablation.json").read_text())["rungs"][0]["rung"] == "bev"
    md = (out / "ablation.md").read_text()
    assert "| zara1 | occlusion |" in md and "common" in md
    assert (out / "ablation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = ablation.ablation_table(result).text()
    assert text.count("\n") > 2 * len(LADDER) and "detector" in text


def test_scores_equal_predict_and_evaluate(ladder, tmp_path):
    _, out, result = ladder
    ds = Dataset.open(out / "detector")
    predict(ds, "linear", "cv", folds=["zara1"], out=tmp_path / "p.npz")
    scored = evaluate(tmp_path / "p.npz", ds, ["zara1"])["folds"]["zara1"]
    mine = next(r for r in result["rungs"] if r["rung"] == "detector")["folds"]["zara1"]
    for key in ("min_ade", "min_fde", "det_min_ade", "det_min_fde", "ego_min_ade"):
        assert mine[key] == pytest.approx(scored[key], rel=1e-12)


def test_resume_reuses_every_rung(ladder, monkeypatch):
    raw, out, result = ladder
    from t2fpv_bench.dataset import build

    def no_build(*args, **kwargs):
        raise AssertionError("rebuilt a rung")

    monkeypatch.setattr(build, "build_dataset", no_build)
    again = ablation.ablate(raw, out, folds=FOLDS, progress=False, tracking_windows=0)
    assert all(r["dataset"]["reused"] for r in again["rungs"])
    for a, b in zip(result["rungs"], again["rungs"], strict=True):
        assert a["folds"] == b["folds"]
        assert a["dataset"]["content_hash"] == b["dataset"]["content_hash"]


def test_a_rung_built_otherwise_is_not_reused(ladder):
    raw, out, _ = ladder
    with pytest.raises(DatasetError, match=r"seed 0, not 3 \(remove it") as err:
        ablation.ablate(raw, out, folds=["eth"], seed=3, progress=False, tracking_windows=0)
    assert "\n" not in str(err.value)
    with pytest.raises(DatasetError, match="other parameters"):
        ablation.ablate(raw, out, folds=["eth"], progress=False)  # tracking windows 200


def test_bad_input_is_one_line(ladder, tmp_path):
    raw, out, _ = ladder
    for kwargs, match in (({"folds": ["nowhere"]}, "unknown fold 'nowhere'"),
                          ({"rungs": ("bev", "lidar")}, "unknown rung 'lidar'"),
                          ({"workers": 0}, "--workers 0"),
                          ({"predictor": "nosuch"}, "predictor 'nosuch' is not installed")):
        with pytest.raises(BenchError, match=match) as err:
            ablation.ablate(raw, tmp_path / "new", progress=False, **kwargs)
        assert "\n" not in str(err.value)
    assert not (tmp_path / "new" / "bev").exists()


def test_common_rows():
    a = np.array([[0, 1, 2, 3], [0, 1, 2, 4]])
    b = np.array([[0, 1, 2, 4], [1, 1, 2, 3], [0, 1, 2, 3]])
    c = np.array([[0, 1, 2, 4]])
    masks = ablation.common_rows([a, b, c])
    assert [m.tolist() for m in masks] == [[False, True], [True, False, False], [True]]


@pytest.mark.parametrize("rung", ["fov", "detector"])
def test_testcard_perceives_a_rung_as_the_build_does(ladder, rung):
    from t2fpv_bench.card.testcard import test_split_arrays
    from t2fpv_bench.perception.params import PerceptionParams

    raw, out, _ = ladder
    mine, _, _ = test_split_arrays(raw, "zara1", PerceptionParams(), 0, source=rung)
    built = Dataset.open(out / rung).split("zara1", "test").arrays
    for name in ("scene_start", "obs", "valid", "heading", "gt_hist", "agent_id", "ego_id"):
        np.testing.assert_array_equal(mine[name], built[name])
