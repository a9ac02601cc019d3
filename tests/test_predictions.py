"""Predictions files: atomic round trip, vectorised id matching, one-line errors."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench.errors import SubmissionError
from t2fpv_bench.predictions import (
    _pack,
    match_agents,
    read_predictions,
    row_folds,
    size_bound,
    write_predictions,
)


def _keys(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    files = np.array(["eth/test/biwi_eth.txt", "univ/test/students001.txt",
                      "univ/test/students003.txt"])
    return {
        "raw_file": files[rng.integers(0, 3, n)],
        "window_start": np.arange(n, dtype=np.int64) // 3 * 10,
        "ego_id": np.arange(n, dtype=np.int64) // 3,
        "agent_id": np.arange(n, dtype=np.int64) % 3,
    }


def _pred(n: int, k: int = 20, dtype: type = np.float32) -> np.ndarray:
    return np.random.default_rng(1).normal(size=(n, k, 12, 2)).astype(dtype)


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_round_trip_and_metadata(tmp_path: Path) -> None:
    keys, pred = _keys(30), _pred(30)
    path = write_predictions(tmp_path / "sub" / "p.npz", keys, pred, {"fold": "eth", "k": 20})
    got = read_predictions(path)
    for name, value in keys.items():
        np.testing.assert_array_equal(got.keys[name], value)
    np.testing.assert_array_equal(got.pred, pred)
    assert got.pred.dtype == np.float32 and got.k == 20 and got.num_agents == 30
    assert got.metadata == {"fold": "eth", "k": 20}
    assert [p.name for p in path.parent.iterdir()] == ["p.npz"]  # no temporary left behind
    # same inputs -> same bytes
    again = write_predictions(tmp_path / "q.npz", keys, pred, {"fold": "eth", "k": 20})
    assert again.read_bytes() == path.read_bytes()
    write_predictions(tmp_path / "d.npz", keys, pred.astype(np.float64))
    assert read_predictions(tmp_path / "d.npz").pred.dtype == np.float64


def test_reads_compressed_and_plain_savez(tmp_path: Path) -> None:
    keys, pred = _keys(6), _pred(6, k=2, dtype=np.float64)
    np.savez_compressed(tmp_path / "c.npz", **keys, pred=pred)
    np.savez(tmp_path / "p.npz", **keys, pred=np.asfortranarray(pred))
    for name in ("c.npz", "p.npz"):
        got = read_predictions(tmp_path / name)
        np.testing.assert_array_equal(got.pred, pred)
        assert got.metadata == {}


def test_write_refuses_bad_input_and_writes_nothing(tmp_path: Path) -> None:
    pred = _pred(5)
    pred[2, 3, 4, 1] = np.nan
    with pytest.raises(SubmissionError, match="NaN or Inf, first at row 2") as exc:
        write_predictions(tmp_path / "p.npz", _keys(5), pred)
    _one_line(exc)
    assert not any(tmp_path.iterdir())


def test_match_agents_any_order() -> None:
    split = _keys(500)
    perm = np.random.default_rng(3).permutation(500)
    pred_keys = {k: v[perm] for k, v in split.items()}
    rows = match_agents(pred_keys, split)
    np.testing.assert_array_equal(rows, perm)


def _expect(pred_keys: dict, split: dict, pattern: str) -> None:
    with pytest.raises(SubmissionError, match=pattern) as exc:
        match_agents(pred_keys, split)
    _one_line(exc)


def test_match_errors() -> None:
    split = _keys(60)
    # missing agents: how many, and one example id
    sub = {k: v[5:] for k, v in split.items()}
    _expect(sub, split, r"5 of 60 agents .* have no prediction, e\.g\. \(raw_file=")
    # unknown id (unknown agent id, and an unknown raw file)
    extra = {k: v.copy() for k, v in split.items()}
    extra["agent_id"][7] = 99
    _expect(extra, split, r"1 predictions name no agent .*agent_id=99")
    other = {k: v.copy() for k, v in split.items()}
    other["raw_file"] = other["raw_file"].astype("<U40")
    other["raw_file"][0] = "zara1/test/crowds_zara01.txt"
    _expect(other, split, r"1 predictions name no agent .*crowds_zara01")
    # duplicated id
    dup = {k: np.concatenate([v, v[3:4]]) for k, v in split.items()}
    _expect(dup, split, r"1 agent id appears more than once")


def test_duplicated_agent_id_in_the_split_is_refused() -> None:
    split = _keys(12)
    dup_split = {k: np.concatenate([v, v[4:5]]) for k, v in split.items()}  # row 4 twice
    w, e, a = (int(split[n][4]) for n in ("window_start", "ego_id", "agent_id"))
    _expect(split, dup_split, r"^dataset split has 1 duplicated agent id, e\.g\. \(raw_file='"
            + f".*', window_start={w}, ego_id={e}, agent_id={a}\\)$")


def test_large_ids_match_one_agent_across_two_windows() -> None:
    """Ids too large to pack into one sort key take the lexsort path, which must still tell
    the windows of one agent apart (same file, ego and agent id, two window starts)."""
    big = 2**40
    split = {
        "raw_file": np.array(["univ/test/students001.txt"] * 6),
        "window_start": np.array([0, 10, 0, 10, 20, 0], dtype=np.int64),
        "ego_id": np.array([2**30, 2**30, 7, 7, 7, 2**30], dtype=np.int64),
        "agent_id": np.array([big, big, 3, 3, 3, 0], dtype=np.int64),
    }
    cols = np.stack([np.zeros(6, np.int64), split["window_start"], split["ego_id"],
                     split["agent_id"]], axis=1)
    assert _pack(cols) is None  # the fallback path
    perm = np.array([1, 4, 3, 0, 2, 5])  # later windows of each agent first
    pred_keys = {k: v[perm] for k, v in split.items()}
    np.testing.assert_array_equal(match_agents(pred_keys, split), perm)
    small = {**split, "ego_id": split["ego_id"] % 11, "agent_id": split["agent_id"] % 13}
    assert _pack(np.stack([cols[:, 0], small["window_start"], small["ego_id"],
                           small["agent_id"]], axis=1)) is not None
    np.testing.assert_array_equal(match_agents({k: v[perm] for k, v in small.items()}, small),
                                  perm)  # the packed path agrees
    # one agent alone in two windows far apart: its rows are neighbours after the sort
    alone = {**{k: v[:2] for k, v in split.items()},
             "window_start": np.array([0, 2**62], dtype=np.int64)}
    assert _pack(np.stack([np.zeros(2, np.int64), *(alone[n] for n in (
        "window_start", "ego_id", "agent_id"))], axis=1)) is None
    np.testing.assert_array_equal(match_agents({k: v[::-1] for k, v in alone.items()}, alone),
                                  [1, 0])


def _write_raw_npz(path: Path, **arrays: np.ndarray) -> Path:
    np.savez(path, **arrays)
    return path


def test_read_errors(tmp_path: Path) -> None:
    keys, pred = _keys(4), _pred(4)

    def bad(path: Path, pattern: str, **kw: int) -> None:
        with pytest.raises(SubmissionError, match=pattern) as exc:
            read_predictions(path, **kw)
        assert str(path) in _one_line(exc)

    bad(tmp_path / "none.npz", "not found")
    (tmp_path / "text.npz").write_text("hello")
    bad(tmp_path / "text.npz", "not an .npz")
    np.save(tmp_path / "arr.npy", pred)
    bad(tmp_path / "arr.npy", "not an .npz")
    obj = _write_raw_npz(tmp_path / "obj.npz", **{**keys, "raw_file": keys["raw_file"].astype(
        object)}, pred=pred)
    bad(obj, "object \\(pickled\\) arrays")
    bad(_write_raw_npz(tmp_path / "miss.npz", **{k: v for k, v in keys.items()
                                                  if k != "ego_id"}, pred=pred), "'ego_id'")
    bad(_write_raw_npz(tmp_path / "extra.npz", **keys, pred=pred, junk=pred),
        "unexpected array 'junk'")
    bad(_write_raw_npz(tmp_path / "shape.npz", **keys, pred=pred[:, :, :6]), r"expected \[A, K")
    bad(_write_raw_npz(tmp_path / "rows.npz", **keys, pred=pred[:3]), r"expected \(3,\)")
    bad(_write_raw_npz(tmp_path / "dtype.npz", **keys, pred=pred.astype(np.float16)),
        "float32 or float64")
    bad(_write_raw_npz(tmp_path / "ints.npz", **{**keys, "agent_id": keys["agent_id"] * 1.0},
                       pred=pred), "'agent_id' has dtype float64")
    inf = pred.copy()
    inf[3, 0, 0, 0] = np.inf
    bad(_write_raw_npz(tmp_path / "inf.npz", **keys, pred=inf), "NaN or Inf, first at row 3")
    good = write_predictions(tmp_path / "good.npz", keys, pred)
    bad(good, "larger than the 1000-byte bound", max_bytes=1000)
    # a compressed file whose contents unpack beyond the bound
    zb = tmp_path / "zip.npz"
    np.savez_compressed(zb, **keys, pred=np.zeros((4000, 20, 12, 2), np.float32))
    assert zb.stat().st_size < 200_000
    with zipfile.ZipFile(zb) as zf:
        assert sum(i.file_size for i in zf.infolist()) > 200_000
    bad(zb, "unpack to", max_bytes=200_000)


def test_size_bound_covers_float64_k20() -> None:
    assert size_bound(1000) >= 2 * 1000 * 20 * 12 * 2 * 8


def test_row_folds() -> None:
    f, s = row_folds(np.array(["eth/test/a.txt", "univ/val/b.txt", "junk.txt"]))
    assert list(f) == ["eth", "univ", ""] and list(s) == ["test", "val", ""]


def test_forged_headers_are_refused_before_allocating(tmp_path: Path) -> None:
    from tests import support

    keys, pred = _keys(4), _pred(4)
    members = {k: support.npy_bytes(v) for k, v in keys.items()}
    data = pred.tobytes()

    def refused(name: str, pred_member: bytes, *expected: str, **other: bytes) -> str:
        path = support.write_members(tmp_path / name, {**members, **other, "pred": pred_member})
        before = path.read_bytes()
        with pytest.raises(SubmissionError) as exc:
            read_predictions(path)
        msg = _one_line(exc)
        assert msg.startswith(f"{path}: ") and all(e in msg for e in expected), msg
        assert path.read_bytes() == before
        return msg

    refused("rows.npz", support.forged_npy("<f4", (10**11, 20, 12, 2), data),
            "'pred.npy' declares shape (100000000000, 20, 12, 2) of <f4 "
            "(192000000000000 bytes) but holds 7680 bytes of data")
    msg = refused("header.npz", support.forged_npy("<f4", (4, 20, 12, 2), data, 200_000),
                  "'pred.npy' has a ", "-byte .npy header, more than the 10000 bytes")
    assert "pickle" not in msg
    # an id array (read by numpy.load before this check existed: a MemoryError traceback)
    refused("ids.npz", support.npy_bytes(pred),
            "'agent_id.npy' declares shape (100000000000,) of <i8 (800000000000 bytes) but "
            "holds 32 bytes", agent_id=support.forged_npy("<i8", (10**11,), bytes(32)))
    # a consistent header of the wrong layout is refused by the header too, as before
    refused("tail.npz", support.forged_npy("<f4", (4, 20, 24), data),
            "'pred' has shape (4, 20, 24), expected [A, K, 12, 2]")
