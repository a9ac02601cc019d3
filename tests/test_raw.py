"""Raw split files: reading, and one clear error line (file and line) for each kind of bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.errors import RawDataError
from t2fpv_bench.raw import natural_key, read_split_file, resolve_raw_dir, split_files


def _write(tmp_path: Path, text: str, name: str = "f.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _error(path: Path) -> str:
    with pytest.raises(RawDataError) as exc:
        read_split_file(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(path) in msg
    return msg


def test_reads_dense_table(tmp_path):
    path = _write(tmp_path, "10\t1\t1.0\t2.0\n10\t2\t3.0\t4.0\n20\t1\t1.5\t2.5\n")
    traj = read_split_file(path, "x/f.txt")
    assert traj.name == "x/f.txt"
    assert traj.frames.tolist() == [10, 20]
    assert traj.ped_ids.tolist() == [1, 2]
    assert traj.xy[1, 0].tolist() == [1.5, 2.5]
    assert np.isnan(traj.xy[1, 1]).all()
    assert traj.present.tolist() == [[True, True], [True, False]]


def test_wrong_column_count_names_line(tmp_path):
    path = _write(tmp_path, "10 1 1.0 2.0\n20 1 1.0\n")
    msg = _error(path)
    assert f"{path}:2:" in msg and "4 columns" in msg and "found 3" in msg


def test_non_numeric_field_names_line_and_column(tmp_path):
    path = _write(tmp_path, "10 1 1.0 2.0\n20 1 abc 2.0\n")
    msg = _error(path)
    assert f"{path}:2:" in msg and "'abc'" in msg and "x" in msg


def test_duplicate_frame_ped_row(tmp_path):
    path = _write(tmp_path, "10 1 1.0 2.0\n10 2 1.0 2.0\n10 1 5.0 6.0\n")
    msg = _error(path)
    assert f"{path}:3:" in msg and "duplicate" in msg and "line 1" in msg


def test_empty_file(tmp_path):
    msg = _error(_write(tmp_path, "\n\n"))
    assert "empty" in msg


def test_missing_file(tmp_path):
    msg = _error(tmp_path / "nope.txt")
    assert "not found" in msg


def test_split_files_natural_order_and_missing_folder(tmp_path):
    folder = tmp_path / "univ" / "test"
    folder.mkdir(parents=True)
    for name in ("students10.txt", "students003.txt", "students2.txt"):
        (folder / name).write_text("10 1 0 0\n")
    assert [p.name for p in split_files(tmp_path, "univ", "test")] == [
        "students2.txt", "students003.txt", "students10.txt"]
    assert natural_key("a2") < natural_key("a10")
    with pytest.raises(RawDataError, match="missing raw folder"):
        split_files(tmp_path, "eth", "test")


def test_resolve_raw_dir_prefers_argument_then_env(tmp_path, monkeypatch):
    monkeypatch.setenv("T2FPV_BENCH_RAW", str(tmp_path))
    assert resolve_raw_dir() == tmp_path
    with pytest.raises(RawDataError, match="--raw"):
        resolve_raw_dir(tmp_path / "absent")
    monkeypatch.delenv("T2FPV_BENCH_RAW")
    monkeypatch.setenv("T2FPV_BENCH_CACHE", str(tmp_path / "cache"))
    with pytest.raises(RawDataError, match="data fetch"):
        resolve_raw_dir()


def test_shared_file_hash_matches_manifest(raw_dir):
    traj = read_split_file(raw_dir / "eth" / "test" / "biwi_eth.txt")
    assert traj.sha256 == "cf8d3fd342a15f409ebc2a1fc76b91a0f06390bd21f1e11410f3859331ab082b"
