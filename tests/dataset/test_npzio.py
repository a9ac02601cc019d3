"""The checked ``.npz`` reader: round trips, and forged members refused by their headers alone."""

from __future__ import annotations

import re
import shutil
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.dataset import Dataset
from t2fpv_bench.dataset.format import SPLIT_SPEC
from t2fpv_bench.dataset.npzio import NpzError, inspect_npz, read_npz, write_npz
from t2fpv_bench.errors import DatasetError
from tests import support

ARRAYS = {
    "x": np.arange(12.0).reshape(3, 4),
    "names": np.array(["ab", "c"]),
    "empty": np.ones((2, 0), bool),
    "ids": np.arange(5, dtype=np.int32),
}


def _same(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert list(got) == list(want)
    for k, v in want.items():
        assert got[k].dtype == v.dtype and got[k].shape == v.shape, k
        np.testing.assert_array_equal(got[k], v)


def test_round_trip_stored_and_compressed(tmp_path: Path) -> None:
    write_npz(tmp_path / "a.npz", ARRAYS)
    _same(read_npz(tmp_path / "a.npz"), ARRAYS)
    fortran = {**ARRAYS, "x": np.asfortranarray(ARRAYS["x"])}
    np.savez_compressed(tmp_path / "c.npz", **fortran)
    _same(read_npz(tmp_path / "c.npz"), ARRAYS)
    members = inspect_npz(tmp_path / "a.npz")
    assert members["x"].shape == (3, 4) and members["x"].nbytes == 96


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_header_declaring_1e11_rows_is_refused_before_allocating(tmp_path: Path) -> None:
    data = np.zeros((4, 8, 2), np.float32).tobytes()
    path = support.write_members(tmp_path / "big.npz", {
        "obs": support.forged_npy("<f4", (10**11, 8, 2), data)})
    tracemalloc.start()
    with pytest.raises(NpzError) as exc:
        read_npz(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 10 * 1024**2
    msg = _one_line(exc)
    assert "'obs.npy' declares shape (100000000000, 8, 2) of <f4 (6400000000000 bytes)" in msg
    assert f"holds {len(data)} bytes of data" in msg


def test_huge_header_is_named_as_such_not_as_pickles(tmp_path: Path) -> None:
    path = support.write_members(tmp_path / "hdr.npz", {
        "obs": support.forged_npy("<f4", (1, 8, 2), bytes(64), header_pad=200_000)})
    with pytest.raises(NpzError) as exc:
        read_npz(path)
    msg = _one_line(exc)
    assert re.search(r"'obs.npy' has a 20\d{4}-byte .npy header, more than the 10000 bytes", msg)
    assert "pickle" not in msg


def test_other_forgeries(tmp_path: Path) -> None:
    def refused(members: dict[str, bytes], pattern: str, **kw) -> None:
        path = support.write_members(tmp_path / "f.npz", members)
        with pytest.raises(NpzError, match=pattern) as exc:
            read_npz(path, **kw)
        _one_line(exc)

    good = support.npy_bytes(np.zeros((3, 8, 2), np.float32))
    refused({"obs": good[:-8]}, r"declares shape \(3, 8, 2\) of <f4 \(192 bytes\) but holds 184")
    refused({"obs": b"\x93NUMPY\x01\x00\xff"}, "ends inside its .npy header|not a .npy")
    refused({"obs": b"hello world, not numpy"}, "no numpy magic string")
    refused({"obs": support.forged_npy("<f4", (-1, 2), b"")}, "malformed .npy header")
    refused({"obs": support.forged_npy("|O", (2,), bytes(16))}, r"object \(pickled\) arrays")
    refused({"obs": good}, "unpack to .* larger than the 100-byte bound", max_bytes=100)
    refused({"obs": support.npy_bytes(np.zeros((3, 8, 2), np.float64))},
            r"'obs.npy' declares <f8 \[3, 8, 2\], expected float32 \[N, 8, 2\]",
            layout=SPLIT_SPEC)
    refused({"obs": support.npy_bytes(np.zeros((3, 8), np.float32))},
            r"expected float32 \[N, 8, 2\]", layout=SPLIT_SPEC)


def test_truncated_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "t.npz"
    write_npz(path, {"obs": np.zeros((1000, 8, 2), np.float32)})
    data = path.read_bytes()
    # keep the central directory (at the end) but cut the member's data short
    with zipfile.ZipFile(path) as zf:
        start = zf.infolist()[0].header_offset
    assert start == 0
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[:200] + data[-300:])
    with pytest.raises((NpzError, zipfile.BadZipFile, OSError)):
        read_npz(cut)


def test_forged_dataset_member_is_one_dataset_error(tiny_ds: Path, tmp_path: Path) -> None:
    root = tmp_path / "ds"
    shutil.copytree(tiny_ds, root)
    split = root / "eth" / "test.npz"
    members = support.npz_members(split)
    n = int(np.load(split)["obs"].shape[0])
    members["obs"] = support.forged_npy("<f4", (10**11, 8, 2), bytes(n * 64))
    support.write_members(split, members)
    support.rehash_manifest(root)  # the forger also rewrites the manifest
    before = split.read_bytes()
    ds = Dataset.open(root)
    with pytest.raises(DatasetError) as exc:
        ds.split("eth", "test")
    msg = _one_line(exc)
    assert str(split) in msg and "declares shape (100000000000, 8, 2)" in msg
    assert split.read_bytes() == before  # nothing written or repaired behind the user's back
