"""A full disk (ENOSPC, simulated by failing the writers) during `run`, `submit` and
`predict`: one line naming the file that could not be written and the reason, exit 2, no
temporary file and no directory left that the command created."""

from __future__ import annotations

import errno
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest

from t2fpv_bench import atomic, cli
from t2fpv_bench.training import checkpoint

FULL = os.strerror(errno.ENOSPC)


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, FULL)


class _FillingFile(io.FileIO):
    """A file on a disk that fills up after ``room`` bytes."""

    room = 200

    def write(self, data):
        if self.tell() + len(data) > self.room:
            _enospc()
        return super().write(data)


def _files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*"))


def test_a_full_disk_under_the_checkpoint_writer_is_one_line(tiny_ds, tmp_path, monkeypatch,
                                                             capsys):
    """Bug: torch's zip writer fails after the OS error ("unexpected pos"): two chained
    tracebacks instead of one line naming the checkpoint."""
    monkeypatch.setattr(checkpoint, "open", lambda path, mode: _FillingFile(path, mode),
                        raising=False)
    out = tmp_path / "r"
    rc = cli.main(["run", "--imputer", "linear", "--predictor", "tests.support:TinyPredictor",
                   "--profile", "smoke", "--folds", "eth", "--dataset", str(tiny_ds), "--out",
                   str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err == [f"t2fpv-bench: error: cannot write {out / 'checkpoints' / 'eth.pt'}: {FULL}"]
    assert _files(out) == ["run.json"]  # no temporary checkpoint, no empty checkpoints/


@pytest.fixture
def finished_run(tiny_ds, tmp_path, capsys) -> Path:
    out = tmp_path / "run"
    assert cli.main(["run", "--imputer", "linear", "--predictor", "cv", "--profile", "smoke",
                     "--folds", "eth", "--dataset", str(tiny_ds), "--out", str(out),
                     "--no-progress"]) == 0
    capsys.readouterr()
    return out


def test_a_full_disk_in_submit_names_the_entry_and_leaves_no_directory(finished_run, tmp_path,
                                                                        monkeypatch, capsys):
    """Bug: "No space left on device" without the path, and an empty --out directory left."""
    name = json.loads((finished_run / "result.json").read_text())["run"]
    monkeypatch.setattr(atomic.os, "fsync", _enospc)
    subs = tmp_path / "subs" / "new"
    rc = cli.main(["submit", str(finished_run), "--out", str(subs)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err == [f"t2fpv-bench: error: cannot write {subs / name}.json: {FULL}"]
    assert not (tmp_path / "subs").exists()


def test_a_full_disk_in_predict_names_the_file_and_leaves_no_directory(tiny_ds, tmp_path,
                                                                        monkeypatch, capsys):
    monkeypatch.setattr(np.lib.format, "write_array", _enospc)
    out = tmp_path / "preds" / "p.npz"
    rc = cli.main(["predict", "--imputer", "linear", "--predictor", "cv", "--dataset",
                   str(tiny_ds), "--folds", "eth", "--out", str(out)])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines()
           if not ln.startswith("predict:")]  # its progress bar
    assert rc == 2
    assert err == [f"t2fpv-bench: error: cannot write {out}: {FULL}"]
    assert list(tmp_path.iterdir()) == []
