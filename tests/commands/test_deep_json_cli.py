"""JSON nested ~10^5 levels deep (a manifest, a run record, an entry, predictions metadata) is
refused before parsing, by every command reading it: one line naming the file, exit 2, nothing
written (the parser recurses: unbounded, it ended in a RecursionError traceback)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench import cli, jsonio

DEPTH = 100_000
DEEP = "[" * DEPTH + "]" * DEPTH


@pytest.fixture(scope="module")
def files(tiny_ds, tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("deep")
    ds = shutil.copytree(tiny_ds, root / "ds")
    (ds / "manifest.json").write_text(DEEP)
    run = root / "run"
    run.mkdir()
    (run / "result.json").write_text('{"schema_version": 2, "folds": ' + DEEP + "}")
    subs = root / "subs"
    subs.mkdir()
    (subs / "entry.json").write_text('{"entry_format": 1, "meta": ' + DEEP + "}")
    pred = root / "pred.npz"
    assert cli.main(["predict", "--imputer", "linear", "--predictor", "cv", "--dataset",
                     str(tiny_ds), "--folds", "eth", "--out", str(pred)]) == 0
    arrays = dict(np.load(pred))
    arrays["metadata"] = np.array(['{"format": ' + DEEP + "}"])
    np.savez(pred, **arrays)
    return {"ds": ds, "run": run, "subs": subs, "pred": pred, "good": tiny_ds}


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize(("argv", "culprit"), [
    (["verify", "{ds}"], "{ds}/manifest.json"),
    (["stats", "{ds}"], "{ds}/manifest.json"),
    (["report", "{run}", "--dataset", "{good}", "--out", "{out}/report.html"],
     "{run}/result.json"),
    (["submit", "{run}", "--out", "{out}/subs"], "{run}/result.json"),
    (["evaluate", "{pred}", "--dataset", "{good}", "--folds", "eth"], "{pred}"),
    (["submit", "{pred}", "--dataset", "{good}", "--name", "x", "--out", "{out}/subs"],
     "{pred}"),
    (["leaderboard", "{subs}", "--out", "{out}/results"], "{subs}/entry.json"),
])
def test_deeply_nested_json_is_one_line(files, tmp_path, capsys, argv, culprit):
    names = {**{k: str(v) for k, v in files.items()}, "out": str(tmp_path / "out")}
    before = {k: _tree(v) if v.is_dir() else v.read_bytes() for k, v in files.items()}
    rc = cli.main([a.format(**names) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err[-3:]
    assert err[0].startswith(f"t2fpv-bench: error: {culprit.format(**names)}: ")
    assert f"deeper than the {jsonio.MAX_JSON_DEPTH} levels" in err[0]
    assert not (tmp_path / "out").exists()
    assert {k: _tree(v) if v.is_dir() else v.read_bytes() for k, v in files.items()} == before


def test_a_json_file_over_the_size_bound_is_one_line(files, monkeypatch, capsys):
    """Bug: the size was never bounded (a huge manifest is read and parsed whole)."""
    size = (files["good"] / "manifest.json").stat().st_size
    monkeypatch.setattr(jsonio, "MAX_JSON_BYTES", size - 1)
    assert cli.main(["stats", str(files["good"])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"t2fpv-bench: error: {files['good'] / 'manifest.json'}: {size} bytes, "
                   f"larger than the {size - 1}-byte bound of a t2fpv-bench JSON file"]


@pytest.mark.parametrize(("text", "depth"), [
    ("", 0), ("1", 0), ("[]", 1), ('[[1], {"a": [2]}]', 3),
    ('["[[[[", {"k]": "\\"[["}]', 2),  # brackets inside strings (escaped quotes too) don't count
])
def test_json_depth(text, depth):
    assert jsonio.json_depth(text) == depth


def test_loads_bounded_takes_the_bound_and_refuses_one_more():
    ok = "[" * jsonio.MAX_JSON_DEPTH + "]" * jsonio.MAX_JSON_DEPTH
    assert jsonio.loads_bounded(ok) is not None
    with pytest.raises(jsonio.JSONBoundError, match=f"nested {jsonio.MAX_JSON_DEPTH + 1} "):
        jsonio.loads_bounded("[" + ok + "]")
