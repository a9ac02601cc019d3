"""Building, freezing and loading the dataset on a tiny synthetic raw tree (5 folds x 3 splits)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.batch import GroundTruthUnavailable, SceneBatch, TrainingBatch
from t2fpv_bench.cli import main
from t2fpv_bench.dataset import Dataset
from t2fpv_bench.dataset import build as build_mod
from t2fpv_bench.dataset.build import build_dataset
from t2fpv_bench.errors import DatasetError
from t2fpv_bench.raw import FOLDS, SPLITS

BASE = {"eth": "biwi_eth", "hotel": "biwi_hotel", "univ": "students001", "zara1": "crowds_zara01",
        "zara2": "crowds_zara02"}


def _file_text(name: str, n_peds: int = 5, n_frames: int = 26) -> str:
    """Pedestrians walking past each other; the same name always gives the same content."""
    rng = np.random.default_rng(sum(name.encode()))
    lines = []
    for p in range(n_peds):
        first = int(rng.integers(0, 4))
        last = n_frames - int(rng.integers(0, 3))
        start = rng.uniform(-4, 4, size=2)
        vel = rng.uniform(-0.5, 0.5, size=2) + [0.4 * (-1) ** p, 0.0]
        for f in range(first, last):
            x, y = start + vel * (f - first)
            lines.append((f * 10, p + 1, x, y))
    lines.sort()
    return "".join(f"{f}\t{p}\t{x:.3f}\t{y:.3f}\n" for f, p, x, y in lines)


def make_raw(root: Path) -> Path:
    """Write a tiny Social-GAN-layout raw tree (distinct names share content across folds)."""
    for fold in FOLDS:
        others = [f for f in FOLDS if f != fold]
        files = {"test": [BASE[fold]], "train": [f"{BASE[o]}_train" for o in others],
                 "val": [f"{BASE[o]}_val" for o in others]}
        for split in SPLITS:
            folder = root / fold / split
            folder.mkdir(parents=True)
            for base in files[split]:
                (folder / f"{base}.txt").write_text(_file_text(base))
    return root


@pytest.fixture(scope="module")
def tiny_raw(tmp_path_factory) -> Path:
    return make_raw(tmp_path_factory.mktemp("raw"))


@pytest.fixture(scope="module")
def sim_pair(tiny_raw, tmp_path_factory):
    out = tmp_path_factory.mktemp("built")
    a = build_dataset(tiny_raw, out / "w1", source="sim", workers=1, progress=False,
                      tracking_windows=3)
    b = build_dataset(tiny_raw, out / "w2", source="sim", workers=2, progress=False,
                      tracking_windows=3)
    return a, b


@pytest.fixture(scope="module")
def bev(tiny_raw, tmp_path_factory):
    return build_dataset(tiny_raw, tmp_path_factory.mktemp("bev") / "ds", source="bev",
                         progress=False)


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def test_same_bytes_for_any_worker_count(sim_pair):
    a, b = sim_pair
    fa, fb = _files(a), _files(b)
    assert set(fa) == {"manifest.json", *[f"{f}/{s}.npz" for f in FOLDS for s in SPLITS]}
    assert fa == fb
    ds = Dataset.open(a)
    assert ds.source == "sim" and len(ds.content_hash) == 64
    m = ds.manifest
    assert m["format_version"] == 2 and m["seed"] == 0 and m["builder_version"] == 4
    assert set(m["raw_values"]) == set(m["raw_files"])
    assert "perception" in m["params"] and m["params"]["assembly"]["min_pixels"] == 100
    assert len(m["raw_files"]) == 45
    tr = m["stats"]["eth"]["test"]
    for key in ("mota", "motp", "idf1", "id_switches", "tracking_eval_windows"):
        assert key in tr
    assert tr["tracking_eval_windows"] == 3


def test_seed_changes_sim_bytes(tiny_raw, sim_pair, tmp_path):
    c = build_dataset(tiny_raw, tmp_path / "s1", source="sim", seed=1, progress=False,
                      tracking_windows=3)
    assert Dataset.open(c).content_hash != Dataset.open(sim_pair[0]).content_hash


def test_sim_scenes_are_consistent(sim_pair):
    ds = Dataset.open(sim_pair[0])
    sd = ds.split("hotel", "test")
    a = sd.arrays
    assert sd.num_scenes == int(a["is_ego"].sum()) > 0
    start = a["scene_start"]
    assert a["is_ego"][start[:-1]].all()
    np.testing.assert_array_equal(a["obs"][a["is_ego"]], a["gt_hist"][a["is_ego"]])
    assert a["valid"][a["is_ego"]].all()
    det = ~a["is_ego"]
    assert np.array_equal(np.isnan(a["obs"][det][..., 0]), ~a["valid"][det])
    assert (a["valid"][det].sum(axis=1) >= 3).all()  # k = 3
    assert (a["agent_id"][det] != a["ego_id"][det]).all()
    assert det.sum() > 0
    stats = ds.stats["hotel"]["test"]
    assert stats["num_ego"] == sd.num_scenes and stats["num_dets"] == int(det.sum())


def test_bev_card_and_loader(bev, tiny_raw):
    ds = Dataset.open(bev)
    for fold in FOLDS:
        for split in SPLITS:
            s = ds.stats[fold][split]
            if s["num_dets"]:
                assert s["det_hist_ade"] == 0.0 and s["fpv_error_rate"] == 0.0
    sd = ds.split("eth", "test")
    a = sd.arrays
    assert a["raw_files"].tolist() == ["eth/test/biwi_eth.txt"]
    batch = sd.scene_batch()
    assert isinstance(batch, SceneBatch) and not isinstance(batch, TrainingBatch)
    with pytest.raises(GroundTruthUnavailable):
        _ = batch.gt_fut
    assert batch.num_agents == sd.num_agents and batch.num_scenes == sd.num_scenes
    tb = sd.training_batch(scenes=[1, 0])
    n0, n1 = np.diff(a["scene_start"][:3])
    assert tb.scene_start.tolist() == [0, n1, n0 + n1]
    np.testing.assert_array_equal(tb.gt_fut[:n1], a["gt_fut"][n0:n0 + n1])
    keys = sd.agent_keys()
    assert set(keys) == {"raw_file", "window_start", "ego_id", "agent_id"}
    assert keys["raw_file"].dtype.kind == "U" and len(keys["raw_file"]) == sd.num_agents
    # stable ids are unique per agent
    ids = set(zip(keys["raw_file"].tolist(), keys["window_start"].tolist(),
                  keys["ego_id"].tolist(), keys["agent_id"].tolist(), strict=True))
    assert len(ids) == sd.num_agents
    # train/val are subsampled (15 %), test is complete
    from t2fpv_bench.dataset.windows import ego_windows
    from t2fpv_bench.raw import read_split_file, split_files

    def n_ego(split):
        return sum(len(ego_windows(read_split_file(p))) for p in split_files(tiny_raw, "eth",
                                                                              split))

    assert ds.stats["eth"]["test"]["num_ego"] == sd.num_scenes == n_ego("test")
    assert 0 < ds.stats["eth"]["train"]["num_ego"] < 0.3 * n_ego("train")


def test_bev_is_seed_independent_of_workers(tiny_raw, bev, tmp_path):
    again = build_dataset(tiny_raw, tmp_path / "again", source="bev", workers=2, progress=False)
    assert _files(again) == _files(bev)


def test_corrupted_and_missing_files_are_named(bev, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(bev, copy)
    target = copy / "zara1" / "val.npz"
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="zara1/val.npz"):
        Dataset.open(copy)
    assert main(["verify", str(copy)]) == 1
    err = capsys.readouterr().err
    assert "zara1/val.npz" in err and "sha256 mismatch" in err
    assert main(["verify", str(bev), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    (copy / "univ" / "test.npz").unlink()
    with pytest.raises(DatasetError, match="univ/test.npz"):
        Dataset.open(copy)
    (copy / "manifest.json").unlink()
    assert main(["verify", str(copy)]) == 2
    assert "manifest.json" in capsys.readouterr().err


def test_interrupted_build_leaves_nothing_complete(tiny_raw, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = build_mod._write_split

    def failing(path, arrays):
        calls["n"] += 1
        if calls["n"] == 4:
            raise RuntimeError("injected failure")
        real(path, arrays)

    monkeypatch.setattr(build_mod, "_write_split", failing)
    out = tmp_path / "parent" / "ds"
    with pytest.raises(RuntimeError, match="injected"):
        build_dataset(tiny_raw, out, source="bev", progress=False)
    assert not out.exists()
    assert list((tmp_path / "parent").iterdir()) == []


def test_existing_output_refused_unless_forced(tiny_raw, bev):
    with pytest.raises(DatasetError, match="already exists"):
        build_dataset(tiny_raw, bev, source="bev", progress=False)


def test_cli_build_and_stats_json(tiny_raw, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["build", "--raw", str(tiny_raw), "--out", str(out), "--source", "bev",
                 "--json"]) == 0
    built = json.loads(capsys.readouterr().out)
    assert built["path"] == str(out) and built["source"] == "bev"
    assert main(["stats", str(out), "--json"]) == 0
    card = json.loads(capsys.readouterr().out)
    assert card["source"] == "bev" and card["content_hash"] == built["content_hash"]
    assert list(card["folds"]) == list(FOLDS)
    for fold in FOLDS:
        assert list(card["folds"][fold]) == list(SPLITS)
        t = card["folds"][fold]["test"]
        assert isinstance(t["num_ego"], int) and isinstance(t["num_dets"], int)
        assert t["dets_per_ego"] == pytest.approx(t["num_dets"] / t["num_ego"])
    assert main(["stats", str(out)]) == 0
    text = capsys.readouterr().out
    assert "paper" in text and "24,334" in text
    assert main(["build", "--raw", str(tiny_raw), "--out", str(out), "--source", "bev"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_cli_sim_tracking_windows_option(tiny_raw, tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["build", "--raw", str(tiny_raw), "--out", str(out), "--tracking-windows", "2",
                 "--workers", "1", "--json"]) == 0
    capsys.readouterr()
    ds = Dataset.open(out)
    assert ds.manifest["params"]["tracking_eval"]["windows_per_split"] == 2
    for fold in FOLDS:
        for split in SPLITS:
            assert ds.stats[fold][split]["tracking_eval_windows"] <= 2
    assert main(["stats", str(out)]) == 0
    assert "MOTA" in capsys.readouterr().out


def _crlf_variant(src: Path, dst: Path) -> Path:
    """Copy a raw tree, rewriting every file with CRLF line endings, trailing spaces and
    extra trailing zeros (the same values, different bytes)."""
    for path in sorted(src.rglob("*.txt")):
        target = dst / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        rows = [ln.split() for ln in path.read_text().splitlines()]
        text = "".join(f"{f} {p}  {x}0 {y}  \r\n" for f, p, x, y in rows)
        target.write_bytes(text.encode())
    return dst


def test_raw_formatting_does_not_change_the_dataset(tiny_raw, sim_pair, tmp_path):
    raw2 = _crlf_variant(tiny_raw, tmp_path / "raw_crlf")
    other = build_dataset(raw2, tmp_path / "crlf", source="sim", progress=False,
                          tracking_windows=3)
    a, b = Dataset.open(sim_pair[0]).manifest, Dataset.open(other).manifest
    assert a["raw_files"] != b["raw_files"]  # the byte hashes differ ...
    assert a["raw_values"] == b["raw_values"]  # ... the parsed values do not
    assert a["content_hash"] == b["content_hash"]
    fa, fb = _files(sim_pair[0]), _files(other)
    assert {k: v for k, v in fa.items() if k.endswith(".npz")} == \
        {k: v for k, v in fb.items() if k.endswith(".npz")}


def _edit_manifest(root: Path, edit) -> None:
    path = root / "manifest.json"
    m = json.loads(path.read_text())
    edit(m)
    path.write_text(json.dumps(m, indent=2) + "\n")


@pytest.mark.parametrize("edit", [
    lambda m: m.update(source="bev"),
    lambda m: m.update(seed=3),
    lambda m: m["stats"]["eth"]["test"].update(num_ego=999),
    lambda m: m["params"]["perception"].update(p_detect_max=0.5),
    lambda m: m["raw_values"].update({"eth/test/biwi_eth.txt": "0" * 64}),
    lambda m: m.update(builder_version="0.1.0"),
], ids=["source", "seed", "stats", "params", "raw_values", "builder_version"])
def test_edited_data_fields_fail_verify_and_open(sim_pair, tmp_path, capsys, edit):
    import shutil

    copy = tmp_path / "edited"
    shutil.copytree(sim_pair[0], copy)
    _edit_manifest(copy, edit)
    with pytest.raises(DatasetError, match="content_hash does not match"):
        Dataset.open(copy)
    assert main(["verify", str(copy)]) == 2
    assert "content_hash does not match" in capsys.readouterr().err


def test_byte_hashes_and_package_version_are_not_data(sim_pair, tmp_path):
    import shutil

    copy = tmp_path / "edited"
    shutil.copytree(sim_pair[0], copy)
    _edit_manifest(copy, lambda m: m.update(package_version="9.9",
                                            raw_files={k: "1" * 64 for k in m["raw_files"]}))
    assert Dataset.open(copy).content_hash == Dataset.open(sim_pair[0]).content_hash


def test_format_1_datasets_still_open_and_verify(bev, tmp_path, capsys):
    """A dataset written by builder 1 (format 1: the content hash covers ``files`` only, the
    package version as builder version, no ``raw_values``) still opens and verifies."""
    import shutil

    from t2fpv_bench.dataset.format import canonical_hash

    old = tmp_path / "old"
    shutil.copytree(bev, old)

    def to_v1(m):
        for key in ("raw_values", "package_version"):
            m.pop(key)
        m.update(format_version=1, builder_version="0.1.0",
                 content_hash=canonical_hash(m["files"]))

    _edit_manifest(old, to_v1)
    ds = Dataset.open(old)
    assert ds.builder_version == 1 and ds.content_hash == canonical_hash(ds.manifest["files"])
    assert main(["verify", str(old)]) == 0
    assert canonical_hash(ds.manifest["files"]) in capsys.readouterr().out
    # a format-2 field in a format-1 manifest is refused
    _edit_manifest(old, lambda m: m.update(raw_values={}))
    with pytest.raises(DatasetError, match="format_version 1 with a format-2 field"):
        Dataset.open(old)


def test_kalman_noise_is_estimated_per_fold_from_its_train_split(tiny_raw, sim_pair, tmp_path):
    import shutil

    from t2fpv_bench.card.kalman_fit import read_fold_noise
    from t2fpv_bench.perception.params import PerceptionParams

    manifest = json.loads((sim_pair[0] / "manifest.json").read_text())
    kalman = manifest["params"]["kalman_noise"]
    assert kalman["estimated_from"] == "train" and set(kalman["folds"]) == set(FOLDS)
    params = PerceptionParams()
    for fold in ("eth", "zara2"):
        _, record = read_fold_noise(tiny_raw, fold, params, 0)
        assert json.loads(json.dumps(record)) == kalman["folds"][fold]  # testcard = builder
    # the test file of a fold does not inform its noise; a train file does
    raw = tmp_path / "raw"
    shutil.copytree(tiny_raw, raw)
    test_file = raw / "eth" / "test" / "biwi_eth.txt"
    test_file.write_text(_file_text("changed", n_peds=7))
    eth = kalman["folds"]["eth"]
    assert json.loads(json.dumps(read_fold_noise(raw, "eth", params, 0)[1])) == eth
    train_file = raw / "eth" / "train" / "biwi_hotel_train.txt"
    train_file.write_text(_file_text("changed too", n_peds=7))
    assert read_fold_noise(raw, "eth", params, 0)[1]["accel_var"] != eth["accel_var"]


def test_fixed_kalman_noise_records_no_estimate_and_tracks_differently(tiny_raw, sim_pair,
                                                                       tmp_path):
    from t2fpv_bench.perception.params import PerceptionParams

    fixed = build_dataset(tiny_raw, tmp_path / "fixed", source="sim", progress=False,
                          tracking_windows=3, params=PerceptionParams(kalman_noise="fixed"))
    manifest = json.loads((fixed / "manifest.json").read_text())
    assert "kalman_noise" not in manifest["params"]
    assert manifest["params"]["perception"]["kalman_noise"] == "fixed"
    a = np.load(sim_pair[0] / "eth" / "test.npz")
    b = np.load(fixed / "eth" / "test.npz")
    assert a["obs"].shape != b["obs"].shape or not np.array_equal(a["obs"], b["obs"],
                                                                  equal_nan=True)


def test_stats_shows_the_kalman_noise(sim_pair, capsys):
    manifest = json.loads((sim_pair[0] / "manifest.json").read_text())
    assert main(["stats", str(sim_pair[0]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kalman_noise"] == manifest["params"]["kalman_noise"]
    assert main(["stats", str(sim_pair[0])]) == 0
    text = capsys.readouterr().out
    assert "Kalman noise, estimated per fold from its train split:\n  eth    R sd" in text
