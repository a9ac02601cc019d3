"""`t2fpv-bench build --force` replaces a t2fpv-bench dataset directory and nothing else; an
``--out`` a build cannot replace (the current directory) is refused before any work."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from t2fpv_bench import cli
from t2fpv_bench.dataset.build import build_dataset
from tests import support as S


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    return S.write_tiny_raw(tmp_path_factory.mktemp("raw"), peds=4, frames=30)


@pytest.fixture(scope="module")
def built(raw, tmp_path_factory) -> Path:
    return build_dataset(raw, tmp_path_factory.mktemp("built") / "ds", source="bev",
                         progress=False)


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(root.rglob("*"))}


def _build(raw: Path, out: str | Path, capsys) -> tuple[int, list[str]]:
    rc = cli.main(["build", "--raw", str(raw), "--out", str(out), "--source", "bev", "--force"])
    return rc, capsys.readouterr().err.strip().splitlines()


@pytest.fixture
def no_build(monkeypatch):
    """Any build work (reading the raw files) fails loudly: the refusals come before it."""
    import t2fpv_bench.dataset.build as build

    def boom(*args, **kwargs):
        raise AssertionError("the build started before --out was checked")

    monkeypatch.setattr(build, "plan_splits", boom)


def test_force_refuses_a_directory_that_is_not_a_dataset(raw, tmp_path, capsys, no_build):
    """Bug: --force deleted whatever directory it was pointed at (thesis.tex gone, exit 0)."""
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("x\n")
    rc, err = _build(raw, precious, capsys)
    assert rc == 2 and len(err) == 1
    assert f"{precious} is not a t2fpv-bench dataset directory" in err[0]
    assert _tree(precious) == {"thesis.tex": b"x\n"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["precious"]  # no partial left


def test_force_refuses_a_dataset_holding_a_foreign_file(built, raw, tmp_path, capsys, no_build):
    """Bug: a dataset directory with a user's file in it is replaced, the file lost."""
    ds = shutil.copytree(built, tmp_path / "ds")
    (ds / "eth" / "notes.txt").write_text("mine\n")
    before = _tree(ds)
    rc, err = _build(raw, ds, capsys)
    assert rc == 2 and len(err) == 1 and "holds eth/notes.txt" in err[0]
    assert _tree(ds) == before


def test_force_out_dot_is_refused_before_the_build(built, raw, tmp_path, capsys, monkeypatch,
                                                    no_build):
    """Bug: ``--out .`` (a dataset directory, --force) failed only after the whole build."""
    ds = shutil.copytree(built, tmp_path / "ds")
    before = _tree(ds)
    monkeypatch.chdir(ds / "eth")
    for out in (".", ".."):
        rc, err = _build(raw, out, capsys)
        assert rc == 2 and len(err) == 1
        assert f"{out} is the current directory or holds it" in err[0]
    assert _tree(ds) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_force_replaces_a_dataset_directory(built, raw, tmp_path, capsys):
    ds = shutil.copytree(built, tmp_path / "ds")
    (ds / "eth" / "test.npz").write_bytes(b"damaged")
    rc, err = _build(raw, ds, capsys)
    assert rc == 0, err
    assert _tree(ds) == _tree(built)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
